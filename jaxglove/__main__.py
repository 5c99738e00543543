import sys

from jaxglove.cli import main

sys.exit(main())
