"""Service settings: one pydantic-settings class, read from `SCAR3D_*` environment variables."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

from scar3d_core.configio import load_config
from scar3d_core.pipeline import PipelineConfig
from service.storage import Storage

MiB = 1024 * 1024


if TYPE_CHECKING:
    from service.gc import RetentionPolicy


class Settings(BaseSettings):
    """Everything an operator sets; each field is the variable `SCAR3D_<FIELD>` (docs/service.md)."""

    model_config = SettingsConfigDict(env_prefix="SCAR3D_", extra="ignore")

    data_dir: Path = Path("scar3d_data")
    """Local state: the SQLite database and the artifact folder by default, job scratch space."""
    database_url: str = ""
    """SQLAlchemy URL; empty: SQLite at `<data_dir>/scar3d.db`. PostgreSQL: postgresql+psycopg://..."""
    storage_url: str = ""
    """fsspec URL of the artifact store (bundles, uploads, results); empty: `<data_dir>/artifacts`."""
    storage_options: dict[str, Any] = Field(default_factory=dict)
    """fsspec options of the store as JSON, e.g. for an S3-compatible server:
    {"key": "...", "secret": "...", "client_kwargs": {"endpoint_url": "http://minio:9000"}}."""
    admin_key: SecretStr | None = None
    """Admin API key (creates sites and site keys). Unset: `scar3d serve` makes one and writes it to
    `<data_dir>/admin_key` (mode 0600); it is never logged."""
    executor: Literal["local", "celery"] = "local"
    """Where jobs run: 'local' = worker processes started by `scar3d serve`; 'celery' = `scar3d worker`
    processes on any machine, fed job ids through the broker."""
    broker_url: str = "redis://127.0.0.1:6379/0"
    """Celery broker (executor 'celery')."""
    queue: str = "scar3d"
    """Celery queue of jobs that need no GPU."""
    gpu_queue: str = "gpu"
    """Celery queue of the job kinds in `gpu_job_kinds` (workers started with `--queues gpu`)."""
    gpu_job_kinds: tuple[str, ...] = ()
    """Job kinds sent to the GPU queue, e.g. ["build"] when GPU workers train baselines."""
    visibility_timeout_s: float = Field(default=12 * 3600, gt=0)
    """Redis broker: an unacknowledged job message is re-delivered after this long; longer than the
    longest job (a duplicate delivery is harmless: the database lease decides who runs)."""
    sweep_s: float = Field(default=15.0, gt=0)
    """`scar3d worker`: how often it re-queues jobs whose worker was lost, re-sends runnable jobs no
    worker has taken and sends webhooks."""
    redispatch_s: float = Field(default=300.0, gt=0)
    """A runnable queued job whose message was sent this long ago without a worker taking it is sent
    again (the message was lost, e.g. with a broker restart without persistence)."""
    workers: int = Field(default=1, ge=0)
    """Jobs run at once by the embedded pool (0: accept jobs but run none, e.g. on an API-only replica)."""
    job_threads: int = Field(default=0, ge=0)
    """Threads a job process gives torch and numba (0: this machine's cores divided by the jobs run
    at once -- `workers`, or `scar3d worker --concurrency` -- and never more than the process
    started with, so OMP_NUM_THREADS / NUMBA_NUM_THREADS still cap it). Jobs at two threads each on
    cores the other jobs keep busy render 1.9x slower than at one (docs/benchmarks.md "Threads")."""
    poll_interval_s: float = Field(default=0.5, gt=0)
    """How often the pool looks for queued jobs and checks running ones."""
    max_attempts: int = Field(default=3, ge=1)
    """A job interrupted this many times (worker crash, restart) fails instead of running again."""
    heartbeat_s: float = Field(default=5.0, gt=0)
    """A running job's worker writes a heartbeat this often."""
    stale_after_s: float = Field(default=120.0, gt=0)
    """A running job without a heartbeat for this long is taken to be lost and re-queued."""
    cancel_grace_s: float = Field(default=30.0, ge=0)
    """After a cancel request, a job that has not stopped by itself is terminated after this long."""
    max_upload_bytes: int = Field(default=1024 * MiB, gt=0)
    """Largest request body accepted (all files of one upload together)."""
    max_batch_images: int = Field(default=64, ge=1)
    """Most photos in one post-change batch."""
    max_baseline_images: int = Field(default=1000, ge=1)
    """Most photos in one baseline upload."""
    max_image_pixels: int = Field(default=50_000_000, gt=0)
    """Largest image (width x height) accepted; larger files are refused before decoding."""
    max_bundle_entries: int = Field(default=20_000, ge=1)
    """Most entries (files and folders) in an imported bundle.zip."""
    max_bundle_bytes: int = Field(default=0, ge=0)
    """Largest total unpacked size of an imported bundle.zip; 0: 4 x `max_upload_bytes`."""
    max_bundle_ratio: float = Field(default=100.0, gt=1)
    """Largest unpacked/packed size ratio of one bundle.zip entry over 1 MiB; a higher one is refused
    as a zip bomb (deflate reaches about 1000 on zeros; real bundle files stay under 10)."""
    max_render_pixels: int = Field(default=4_000_000, gt=0)
    """Largest render the `/render` endpoint makes."""
    public_url: str = ""
    """The API's address as clients see it (e.g. https://scar3d.example.org), for absolute links
    such as the rerun web viewer's; empty: the address of each request."""
    recording_link_s: float = Field(default=24 * 3600, gt=0)
    """A job's signed recording link (openable by the rerun web viewer without a key) is valid this long."""
    keep_alive_s: float = Field(default=30.0, gt=0)
    """Idle HTTP keep-alive connections are closed after this long (pollers reuse theirs)."""
    retry_after_s: int = Field(default=2, ge=1)
    """`Retry-After` sent with a job that has not finished."""
    webhook_attempts: int = Field(default=5, ge=1)
    """Calls of a job's webhook before giving up (a failing webhook never fails the job)."""
    webhook_backoff_s: float = Field(default=1.0, ge=0)
    """First wait between webhook attempts; doubled after each."""
    webhook_timeout_s: float = Field(default=10.0, gt=0)
    """Timeout of one webhook call."""
    retention: dict[str, int] = Field(default_factory=dict)
    """Default retention policy of sites without their own (JSON object of service.gc.RetentionPolicy
    fields: keep_last, daily_days, weekly_weeks, monthly_months); unset fields: the policy's defaults."""
    gc_every_s: float = Field(default=3600.0, ge=0)
    """The embedded pool and `scar3d worker` apply the retention policies this often (0: only
    `scar3d gc` does)."""
    job_results_days: float = Field(default=0.0, ge=0)
    """The stored change results of jobs that finished more than this many days ago are deleted by
    the collection (0: kept for ever). Their summaries stay (GET /v1/sites/{site}/changes lists their
    change objects); their masks, renders and recording answer 410 result-expired."""
    gc_grace_s: float = Field(default=6 * 3600.0, gt=0)
    """Unused stored chunks and version folders younger than this are not collected (longer than the
    time a job takes from writing its new version's chunks to committing it)."""
    pipeline_config: Path | None = None
    """JSON file of `scar3d_core.pipeline.PipelineConfig` (the same file `scar3d ... --config` reads);
    unset: the defaults."""

    @property
    def resolved_database_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data_dir / 'scar3d.db').resolve()}"

    @property
    def resolved_storage_url(self) -> str:
        return self.storage_url or str((self.data_dir / "artifacts").resolve())

    def storage(self) -> Storage:
        """The artifact store these settings name."""
        return Storage(self.resolved_storage_url, **self.storage_options)

    @property
    def scratch_dir(self) -> Path:
        return self.data_dir / "scratch"

    @property
    def index_cache_dir(self) -> Path:
        """Feature indexes built for versions that carry none (imports), keyed by the bundle's hashes;
        kept between jobs so a retry or a second job on such a version does not build it again.
        `localize.cache_dir` of the pipeline config, when set, is used instead."""
        return self.data_dir / "cache" / "index"

    @cached_property
    def pipeline(self) -> PipelineConfig:
        return load_config(PipelineConfig, self.pipeline_config)

    def retention_policy(self) -> RetentionPolicy:
        """The default retention policy (`retention`)."""
        from service.gc import RetentionPolicy

        return RetentionPolicy.from_dict(self.retention)

    def admin_key_value(self) -> str | None:
        return self.admin_key.get_secret_value() if self.admin_key is not None else None
