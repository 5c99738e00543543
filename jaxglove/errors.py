"""The one exception type that the command line turns into a one-line message."""


class JaxgloveError(Exception):
    """A user-facing error: bad input, bad file, bad configuration.

    The CLI prints ``jaxglove: error: <message>`` on stderr and exits with status 2, no traceback.
    Raise it (or a subclass) with a message that names the file, key, column or row at fault.
    """
