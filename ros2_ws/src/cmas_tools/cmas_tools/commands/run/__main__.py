"""``python -m cmas_tools.commands.run``: the same as ``cmas run``."""

import sys

from cmas_tools.commands.run import main

sys.exit(main())
