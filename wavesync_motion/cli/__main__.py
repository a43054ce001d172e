"""``python -m wavesync_motion.cli``: the same as ``wavesync``."""
import sys

from . import main

sys.exit(main())
