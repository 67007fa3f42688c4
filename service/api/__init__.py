"""The wire messages of both interfaces (pydantic), their protobuf twins (pb/, generated from
proto/) and the conversion between them. Imports neither open3d nor onnxruntime."""
