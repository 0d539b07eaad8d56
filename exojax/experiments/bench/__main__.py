"""`python -m exojax.experiments.bench`: the benchmark's command line."""

import sys

from exojax.experiments.bench.cli import main

sys.exit(main())
