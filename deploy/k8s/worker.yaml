# The compute nodes: `homogenizer worker` claims jobs from the PostgreSQL
# queue (FOR UPDATE SKIP LOCKED, leases), one job at a time per replica
# here; /healthz, /readyz and /metrics on port 9090 (--metrics-bind, no job
# API). hpa.yaml scales the replica count with the queue depth.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: homogenizer-worker
  labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: worker}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: worker}
  template:
    metadata:
      labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: worker}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      automountServiceAccountToken: false
      # above --grace-period (120 s): at SIGTERM (a scale-down, a rollout) the
      # running job gets 120 s to finish, then it is stopped and re-queued
      # (not counted as an attempt) before the kubelet's SIGKILL
      terminationGracePeriodSeconds: 150
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: worker
          image: homogenizer:0.1.0
          args: [worker]
          ports:
            - {name: metrics, containerPort: 9090}
          env:
            - {name: HOMOGENIZER_METRICS_BIND, value: "0.0.0.0:9090"}
            - name: HOMOGENIZER_DATABASE
              valueFrom: {secretKeyRef: {name: homogenizer-database, key: url}}
            - name: HOMOGENIZER_NODE_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - {name: HOMOGENIZER_WORKERS, value: "1"}
            # rayon threads of the job: match the CPU request
            - {name: HOMOGENIZER_THREADS, value: "2"}
            - {name: HOMOGENIZER_GRACE_PERIOD, value: "120"}
            - {name: HOMOGENIZER_LEASE_SECONDS, value: "30"}
            - {name: HOMOGENIZER_DATABASE_CONNECTIONS, value: "4"}
            - {name: HOMOGENIZER_CACHE, value: database}
            - {name: HOMOGENIZER_LOG_JSON, value: "true"}
          readinessProbe:
            httpGet: {path: /readyz, port: metrics}
            periodSeconds: 10
          livenessProbe:
            # answered by the async runtime while the job runs on blocking threads
            httpGet: {path: /healthz, port: metrics}
            periodSeconds: 10
            failureThreshold: 6
          startupProbe:
            httpGet: {path: /healthz, port: metrics}
            periodSeconds: 2
            failureThreshold: 60
          resources:
            # The job cost model (README "Measured"): peak memory grows with
            # the fine mesh, 704 MiB for 104 448 fine tets (about 7 KiB per
            # tet), so 2 GiB fits the api's --max-elements of 300 000 with
            # room for the result's JSON; a job's CPU is its --threads.
            requests: {cpu: "2", memory: 2Gi}
            limits: {memory: 3Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
