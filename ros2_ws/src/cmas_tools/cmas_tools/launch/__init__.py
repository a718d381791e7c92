"""Starting a run: node parameters from a scenario, processes, the one-process team."""
