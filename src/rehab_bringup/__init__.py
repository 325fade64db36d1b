"""Starting the graph: the node table, CLI arguments, process supervision, the
composed single-process mode, and progress output."""
