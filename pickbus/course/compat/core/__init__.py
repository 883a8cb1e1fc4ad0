"""``core``: the course framework's package (interfaces, utils, safety) on pickbus."""
