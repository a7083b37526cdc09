"""Ground station for cooperative transport of a bar by two quadrotors."""

__version__ = "0.1.0"
