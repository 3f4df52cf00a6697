"""``python -m pipeline``: the same as the ``disk-assembly`` console script."""

from pipeline.launch import main

main()
