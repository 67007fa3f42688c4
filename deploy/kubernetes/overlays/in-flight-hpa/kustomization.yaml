# Scale on what a cell feels: requests running or queued per replica (graspd_in_flight, from
# /metrics), through the Prometheus adapter (its rule: prometheus-adapter-rules.yaml).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
patches:
  - path: in-flight.yaml
    target:
      kind: HorizontalPodAutoscaler
      name: graspd
