# graspd for many cells: kubectl apply -k deploy/kubernetes/base (CPU replicas). Overlays:
# overlays/gpu (one GPU per replica), overlays/in-flight-hpa (scale on requests in flight
# through the Prometheus adapter instead of CPU). See deploy/kubernetes/README.md.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - cells.yaml
  - hpa.yaml
  - pdb.yaml
