"""Animation and export: jaw fit, rendering, photo warp, file formats."""
