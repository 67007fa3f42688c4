"""The `graspd` command line, and flags and environment variables made from pydantic settings."""
