"""Pure numerics: numpy and numba only (no Qt, no SQLite, no file formats)."""
