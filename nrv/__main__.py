"""``python -m nrv`` = the ``nrv`` console script."""
import sys

from nrv.cli import main

sys.exit(main())
