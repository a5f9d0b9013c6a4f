# Authentication of a message that can move a joint (MAVLink 2 message signing, adapted to DDS).
# The sender holds the deployment's secret key (hexo-keygen); the receiver recomputes
#   mac = HMAC-SHA256(key, b"HEXO-SIG-1" | type name | 0 | link_id | timestamp | canonical encoding
#         of the message without this field)[:16]
# (a deterministic field-by-field encoding, not CDR: Fast CDR leaves alignment padding uninitialised,
# so the same message serializes to different bytes; see hexo_common/ros_signing.py).
# and rejects the message when the mac differs (forged or unsigned), or when the timestamp is not
# strictly greater than the last one accepted from the same link_id (replayed), or lies further
# in the future than the receiver's tolerance, or older than its max age. See hexo_common/signing.py.

# Sender identity (one per publishing process role: generator, adapter, operator console, ...).
uint8 link_id

# Microseconds since the Unix epoch (wall clock of the signer), strictly increasing per link_id.
uint64 timestamp

# Truncated HMAC-SHA256 (16 bytes); empty = unsigned.
uint8[] mac
