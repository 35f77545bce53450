# The PostgreSQL URL. Replace the placeholder (or create the Secret from your secret
# store: kubectl create secret generic meshdeploy-database --from-literal=url=postgres://...).
apiVersion: v1
kind: Secret
metadata:
  name: meshdeploy-database
  labels:
    app.kubernetes.io/name: meshdeploy
type: Opaque
stringData:
  url: "postgres://meshdeploy:CHANGE-ME@postgres.meshdeploy.svc.cluster.local:5432/meshdeploy"
