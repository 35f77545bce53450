apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: meshdeploy
  labels:
    app.kubernetes.io/name: meshdeploy
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: meshdeploy
