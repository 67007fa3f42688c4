"""`graspd serve`: settings, the shared GraspService, the HTTP and gRPC servers, the work
queue, metrics and logs."""
