"""File formats and the snapshot database; depends on core only."""
