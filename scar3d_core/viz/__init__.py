"""rerun recordings of jobs (`recording.rrd`)."""

from scar3d_core.viz.recording import RecordingConfig, write_recording

__all__ = ["RecordingConfig", "write_recording"]
