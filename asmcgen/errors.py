"""The exceptions a user can cause.

Everything a user can get wrong (a configuration, a path, an argument, a missing or failing
external tool) raises `UserError` with a message that names the file and the key, or the tool.
The command line prints the message as one line, without a traceback, and exits with status 2.
Any other exception is a bug of asmcgen: the command line shows its traceback, asks for a report
and exits with status 1.
"""


class UserError(Exception):
    """A problem with the user's input, reported as one clear line."""


class ToolError(UserError):
    """An external tool (gcc, make, qemu-arm, valgrind) is missing, failed or timed out: a
    problem of the machine or of its input, not of asmcgen, so reported like a `UserError`."""
