"""The wire: message types, zenoh keys and schema names (:mod:`~vision_rc.wire.messages`)
and the transport the services talk through (:mod:`~vision_rc.wire.transport`: zenoh and
an in-memory twin with one protocol).
"""
