"""``python -m dsrl_drake``: the ``dsrl`` command."""

from dsrl_drake.cli.main import main

raise SystemExit(main())
