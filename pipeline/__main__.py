"""``python -m pipeline``: the same as the ``disk-assembly`` console script."""

from pipeline.cli import main

main()
