"""``python -m toolkit`` -> :func:`toolkit.cli.main`."""

from toolkit.cli import main

raise SystemExit(main())
