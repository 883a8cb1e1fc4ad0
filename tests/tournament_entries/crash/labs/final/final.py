"""A course entry that crashes at import (tests/test_tournament.py)."""
raise RuntimeError("this entry crashes at import")
