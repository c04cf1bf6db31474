import sys

from fmgrasp_env.cli import main

if __name__ == "__main__":  # evaluation workers (spawn) re-import this module
    sys.exit(main())
