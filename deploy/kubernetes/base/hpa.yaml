# The simple default: CPU. A detection keeps both of a replica's cores busy, so sustained use
# above 70 % of the request means requests have started to queue.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: graspd
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: graspd
  minReplicas: 2
  maxReplicas: 20
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
