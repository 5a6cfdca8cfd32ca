"""The robot cell: its typed description (schema), the files it names (geometry io) and the built models (build)."""
