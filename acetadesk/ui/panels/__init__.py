"""One panel per workflow step (the right-hand side of the window)."""
