"""The bundle's entry point: `acetadesk.cli.main`, after the two things a frozen program must do first.

- `multiprocessing.freeze_support()`: the filter and the slicer's geometry run in spawned child
  processes (`acetadesk.processes`); in a bundle a child is the program itself started with
  ``--multiprocessing-fork``, which this call turns into the child's work instead of a second window.
- Qt binding for pyvistaqt (qtpy): PySide6, the only one bundled.
"""

import multiprocessing
import os
import sys

if __name__ == "__main__":
    multiprocessing.freeze_support()
    os.environ.setdefault("QT_API", "pyside6")
    from acetadesk.cli import main

    sys.exit(main())
