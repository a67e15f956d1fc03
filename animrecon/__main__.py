import sys

from animrecon.cli import main

sys.exit(main())
