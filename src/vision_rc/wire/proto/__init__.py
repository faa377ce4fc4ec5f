"""The project's own protobuf types: ``vision_rc.proto`` (checked in, explicit field
numbers) and ``vision_rc_pb2`` generated from it by ``protoc`` (the command is at the top
of the ``.proto``; ``tests/messages/test_proto.py`` checks the two agree).

Read the types through :mod:`vision_rc.wire.messages`, not from here.
"""
