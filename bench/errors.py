"""The one exception type for mistakes a user can make on the command line."""

from __future__ import annotations


class UserError(Exception):
    """A user's mistake (bad option, unknown name, bad file).

    The CLI prints ``perdpp: <message>`` on one line and exits with code 2.
    Library code raises ``ValueError`` for the same mistakes; the CLI converts
    those raised while parsing user input into this type.
    """
