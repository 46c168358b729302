"""The PyQt6 + pyvistaqt application; depends on storage and core."""
