"""``python -m hipbi_ros.bench`` = ``hipbi-bench``."""

import sys

from hipbi_ros.bench.cli import main

sys.exit(main())
