import sys

from busuq.cli import main

sys.exit(main())
