"""MAVLink 2 message signing for the companion's and the embedded simulator's pymavlink links.

The standard library only (it works on the pymavlink connections it is given), so that the
embedded simulator's links can sign as the companion's do: it is the one part of `companion/`
that `sim_bridge/` imports. `keys` reads a key file (64 hex digits, or a passphrase hashed as MAVProxy's
`signing setup` does), `guard` turns pymavlink's signing on for a connection and adds the replay
and thread-safety rules that pymavlink leaves out.
"""

from .guard import SignatureGuard, SigningConfig, enable_signing, packet_timestamp, signing_timestamp
from .keys import KEY_BYTES, SigningKeyError, key_from_text, load_key, passphrase_key

__all__ = ["KEY_BYTES", "SignatureGuard", "SigningConfig", "SigningKeyError", "enable_signing", "key_from_text",
           "load_key", "packet_timestamp", "passphrase_key", "signing_timestamp"]
