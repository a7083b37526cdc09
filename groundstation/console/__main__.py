"""``python -m groundstation.console --demo``: the console on a fake 100 Hz loop."""

import sys

from groundstation.console.terminal import main

sys.exit(main())
