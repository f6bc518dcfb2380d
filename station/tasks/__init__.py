"""The tasks as episode functions of the runner: single target, retrieve, clear the table."""
