"""``python -m faultbed``: the same command line as the ``faultbed`` script."""

from faultbed.detector.cli import main

main()
