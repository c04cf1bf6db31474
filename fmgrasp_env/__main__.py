import sys

from fmgrasp_env.cli import main

sys.exit(main())
