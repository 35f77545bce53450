apiVersion: v1
kind: Service
metadata:
  name: meshdeploy
  labels:
    app.kubernetes.io/name: meshdeploy
spec:
  selector:
    app.kubernetes.io/name: meshdeploy
  ports:
    - name: http
      port: 8080
      targetPort: http
      appProtocol: http
    - name: grpc
      port: 50051
      targetPort: grpc
      # HTTP/2: use an L7 (gRPC-aware) load balancer or a client-side balancer so that
      # long-lived gRPC connections spread over the pods.
      appProtocol: kubernetes.io/h2c
