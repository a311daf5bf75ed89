"""The one exception a user can cause.

Everything a user can get wrong (a configuration, a path, an argument) raises `UserError` with a
message that names the file and the key. The command line prints the message, without a
traceback, and exits with status 2.
"""


class UserError(Exception):
    """A problem with the user's input, reported as one clear line."""
