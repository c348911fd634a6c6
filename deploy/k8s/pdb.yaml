apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: cambiumd
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: cambiumd
