import json
import os
import sys

from animrecon.cli import chain, main

if len(sys.argv) == 3 and sys.argv[1] == "--batch-chain":  # one folder's stages for `animrecon batch`
    code = chain(*json.loads(sys.argv[2]))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # every artifact is closed and renamed: skip tearing torch and open3d down
sys.exit(main())
