"""Who may see the page and who may command (pure rules, no I/O).

On a loopback address the page and its event stream are open to this
machine; on any other address they need the token. Commands need the
token always: the page the view serves carries it, so a page of another
origin (which cannot read ours) cannot command.
"""

from __future__ import annotations

import hmac
import secrets

#: Bytes of randomness in a generated token (as Jupyter's 24).
TOKEN_BYTES = 24
TOKEN_HEADER = "X-SkyNet-Token"
TOKEN_QUERY = "token"


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


class Access:
    """The token of one view and whether viewing needs it."""

    def __init__(self, token: str, *, view_needs_token: bool) -> None:
        if not token:
            raise ValueError("empty token")
        self.token = token
        self.view_needs_token = view_needs_token

    def valid(self, given: str | None) -> bool:
        return bool(given) and hmac.compare_digest(given.encode(), self.token.encode())

    def may_view(self, given: str | None) -> bool:
        return not self.view_needs_token or self.valid(given)

    def may_command(self, given: str | None) -> bool:
        return self.valid(given)
