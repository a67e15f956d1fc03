import json
import sys

from animrecon.cli import chain, main

if len(sys.argv) == 3 and sys.argv[1] == "--batch-chain":  # one folder's stages for `animrecon batch`
    sys.exit(chain(*json.loads(sys.argv[2])))
sys.exit(main())
