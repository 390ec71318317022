"""Negotiation messages on the wire: the MAVLink 2 dialect (``dmpc.xml``) and the signed, fragmenting codec."""
