# Computes saturate the CPU they are given: scale on CPU utilisation.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: cambiumd
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: cambiumd
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
