"""Generated from proto/ by grpc_tools.protoc (see tests/test_proto.py); do not edit."""
