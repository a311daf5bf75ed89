"""`python -m asmcgen`: the same as the `asmcgen` command."""

import sys

from .cli import main

sys.exit(main())
