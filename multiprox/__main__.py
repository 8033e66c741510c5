import sys

from multiprox.cli import main

sys.exit(main())
