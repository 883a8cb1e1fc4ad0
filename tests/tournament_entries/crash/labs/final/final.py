"""A course entry that crashes at import (tests/system/test_tournament.py)."""
raise RuntimeError("this entry crashes at import")
