- op: replace
  path: /spec/template/spec/containers/0/image
  value: graspd:gpu
- op: replace
  path: /spec/template/spec/containers/0/env/1
  value:
    name: GRASPD_DEVICE
    value: cuda
- op: add
  path: /spec/template/spec/containers/0/resources/limits/nvidia.com~1gpu
  value: 1
- op: add
  path: /spec/template/spec/tolerations
  value:
    - key: nvidia.com/gpu
      operator: Exists
      effect: NoSchedule
