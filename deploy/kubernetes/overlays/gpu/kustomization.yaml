# One NVIDIA GPU per replica (the NVIDIA device plugin's nvidia.com/gpu resource): the GPU
# image, --device cuda (a replica whose CUDA provider cannot start refuses to start rather than
# run on its CPU), scheduled onto GPU nodes tainted nvidia.com/gpu.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
patches:
  - path: gpu.yaml
    target:
      kind: Deployment
      name: graspd
