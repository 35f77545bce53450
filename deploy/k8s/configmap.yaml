apiVersion: v1
kind: ConfigMap
metadata:
  name: meshdeploy
  labels:
    app.kubernetes.io/name: meshdeploy
data:
  MESHDEPLOY_HTTP: "0.0.0.0:8080"
  MESHDEPLOY_GRPC: "0.0.0.0:50051"
  # Worker threads per pod; match the CPU request below.
  MESHDEPLOY_WORKERS: "2"
  MESHDEPLOY_QUEUE_LIMIT: "1000"
  # Seconds a worker's lease on a job lasts without renewal; a crashed pod's jobs are
  # picked up by another pod this long after it died.
  MESHDEPLOY_LEASE: "30"
  RUST_LOG: "info"
