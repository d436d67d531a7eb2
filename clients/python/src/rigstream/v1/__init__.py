"""Generated protobuf and gRPC modules of ``rigstream.v1`` (``generate.sh``; do not edit)."""
