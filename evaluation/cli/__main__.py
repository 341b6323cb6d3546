"""`python -m navplan.evaluation.cli ...`: the `navplan` command without its console script."""

import sys

from navplan.evaluation.cli.main import main

sys.exit(main())
