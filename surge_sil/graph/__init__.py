"""Running the node graph: `surge-sil run` (one OS process per node, or composed in one process)."""
