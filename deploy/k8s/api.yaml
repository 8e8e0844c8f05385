# The API nodes: `homogenizer serve --role api` (validates, queues, answers;
# runs no jobs). All job state is in PostgreSQL, so any replica answers for
# any job and the Service balances over them freely (event streams too).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: homogenizer-api
  labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: api}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: api}
  strategy:
    type: RollingUpdate
    rollingUpdate: {maxUnavailable: 0, maxSurge: 1}
  template:
    metadata:
      labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: api}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      automountServiceAccountToken: false
      # above --grace-period (30 s): at SIGTERM the node stops taking jobs,
      # readiness turns 503, requests in flight finish, then it exits
      terminationGracePeriodSeconds: 45
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: api
          image: homogenizer:0.1.0
          args: [serve, --role, api]
          ports:
            - {name: http, containerPort: 8080}
          env:
            - {name: HOMOGENIZER_BIND, value: "0.0.0.0:8080"}
            - name: HOMOGENIZER_DATABASE
              valueFrom: {secretKeyRef: {name: homogenizer-database, key: url}}
            - name: HOMOGENIZER_API_TOKEN
              valueFrom: {secretKeyRef: {name: homogenizer-api-token, key: token}}
            - name: HOMOGENIZER_NODE_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - {name: HOMOGENIZER_GRACE_PERIOD, value: "30"}
            - {name: HOMOGENIZER_DATABASE_CONNECTIONS, value: "8"}
            # the worker's memory request below fits jobs of this size (see worker.yaml)
            - {name: HOMOGENIZER_MAX_ELEMENTS, value: "300000"}
            - {name: HOMOGENIZER_CACHE, value: database}
            - {name: HOMOGENIZER_LOG_JSON, value: "true"}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            # the first start applies migrations (PostgreSQL advisory lock)
            httpGet: {path: /healthz, port: http}
            periodSeconds: 2
            failureThreshold: 60
          resources:
            # the work here is parsing and validating submissions (bodies up
            # to --max-body-bytes, 64 MiB) and answering from the database
            requests: {cpu: 250m, memory: 256Mi}
            limits: {memory: 1Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
---
apiVersion: v1
kind: Service
metadata:
  name: homogenizer-api
  labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: api}
spec:
  selector: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: api}
  ports:
    - {name: http, port: 80, targetPort: http}
