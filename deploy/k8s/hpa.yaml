apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: meshdeploy
  labels:
    app.kubernetes.io/name: meshdeploy
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: meshdeploy
  minReplicas: 2
  maxReplicas: 20
  metrics:
    # The workers are CPU-bound: scale on CPU.
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      # Jobs take seconds to minutes: do not flap.
      stabilizationWindowSeconds: 300
