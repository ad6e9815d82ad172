"""``python -m acetadesk.printing.simulator --pty | --tcp PORT``: serve a simulated Ultimaker 2+."""

import sys

from acetadesk.printing.simulator.serving import main

sys.exit(main())
