# HTTP and gRPC inside the cluster. gRPC connections are long-lived and HTTP/2 multiplexes
# every call of a gateway onto one, so a ClusterIP balances connections, not calls: gateways
# that stream should use graspd-grpc (headless: every replica's address, for client-side
# round-robin, e.g. grpc's "dns:///graspd-grpc:50051" with the round_robin policy) or an L7
# proxy (Envoy, Linkerd, an ingress that speaks gRPC).
apiVersion: v1
kind: Service
metadata:
  name: graspd
spec:
  selector:
    app: graspd
  ports:
    - name: http
      port: 8080
      targetPort: http
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: v1
kind: Service
metadata:
  name: graspd-grpc
spec:
  clusterIP: None
  selector:
    app: graspd
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
