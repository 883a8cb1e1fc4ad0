"""pickbus services (installed as ``pickbus.services``): one folder per service."""
