"""``python -m freqsolver``: the same as the ``freqsolver`` command."""

from .cli import main

raise SystemExit(main())
