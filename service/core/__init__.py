"""The scene format, rigid-body geometry, settings and error kinds: numpy and pydantic only."""
