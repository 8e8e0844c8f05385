# The two secrets the other manifests read. An example: create the real ones
# out of band (never commit a password), e.g.
#   kubectl create secret generic homogenizer-database \
#     --from-literal=url='postgres://homogenizer:PASSWORD@db.internal:5432/homogenizer'
#   kubectl create secret generic homogenizer-api-token --from-literal=token="$(openssl rand -hex 32)"
# The URL reaches the processes as HOMOGENIZER_DATABASE (an environment
# variable from the Secret: in no command line, not in the pod spec).
# A managed database over TLS: add ?sslmode=verify-full to the URL and mount
# the provider's CA bundle, named by HOMOGENIZER_DATABASE_CA_FILE (README,
# "TLS to PostgreSQL").
apiVersion: v1
kind: Secret
metadata:
  name: homogenizer-database
  labels: {app.kubernetes.io/name: homogenizer}
type: Opaque
stringData:
  url: postgres://homogenizer:CHANGE-ME@postgres:5432/homogenizer
---
apiVersion: v1
kind: Secret
metadata:
  name: homogenizer-api-token
  labels: {app.kubernetes.io/name: homogenizer}
type: Opaque
stringData:
  token: CHANGE-ME
