"""SCaR-3D as a library: scenes, rendering, registration, change detection and updates.

Nothing in this package imports the web service, a database or FastAPI.
"""

__version__ = "0.1.0"
