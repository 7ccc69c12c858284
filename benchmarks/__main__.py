"""``python -m benchmarks``: :func:`benchmarks.bench.main`."""

import sys

from benchmarks.bench import main

sys.exit(main())
