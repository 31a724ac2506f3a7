"""``python -m tablesim.dataset.check DIR [--max-problems N]``."""

from tablesim.dataset.check import main

raise SystemExit(main())
