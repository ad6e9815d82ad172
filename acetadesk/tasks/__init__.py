"""Work run without a window: the child-process tasks of the window and the headless pipeline.

The window starts them with `acetadesk.base.processes.run_in_process(function, ...)`: functions,
not strings, so that mypy, the import contracts and the bundle scan see them.
"""
