"""``python -m nnrls``: the command line (as the ``nnrls`` script)."""

from nnrls.cli import main

raise SystemExit(main())
