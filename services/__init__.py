"""pickbus services (package ``services``): one folder per service."""
