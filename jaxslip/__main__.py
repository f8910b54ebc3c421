"""``python -m jaxslip``: the ``jaxslip`` command line (``jaxslip --help``)."""

import sys

from jaxslip.cli.main import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
