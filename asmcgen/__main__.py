"""`python -m asmcgen` and the `asmcgen` command."""

import sys


def main() -> int:
    """The command line; a Ctrl-C while its libraries load (CasADi, NumPy: seconds) is one
    line and status 130, as it is once a command runs."""
    try:
        from .cli import main as run
    except KeyboardInterrupt:
        print("asmcgen: interrupted", file=sys.stderr)
        return 130
    return run()


if __name__ == "__main__":
    sys.exit(main())
