"""The scar3d web service (FastAPI, database, job execution); built on `scar3d_core.pipeline`.

Nothing is here yet: the service is issue 8. `scar3d_core` never imports this package.
"""
