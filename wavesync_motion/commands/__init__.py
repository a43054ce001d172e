"""One module per ``wavesync`` subcommand; see :mod:`wavesync_motion.cli`."""
