# The migration step of a deployment: `homogenizer migrate` applies
# migrations/postgres and exits. Run it (a new Job name per release, or
# delete the old one) before rolling out a new image; the api and worker
# pods also apply migrations at start, under PostgreSQL's advisory lock,
# so a missed run is not fatal, only slower to start.
apiVersion: batch/v1
kind: Job
metadata:
  name: homogenizer-migrate
  labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: migrate}
spec:
  backoffLimit: 4
  activeDeadlineSeconds: 600
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: migrate}
    spec:
      restartPolicy: OnFailure
      automountServiceAccountToken: false
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: migrate
          image: homogenizer:0.1.0
          args: [migrate]
          env:
            - name: HOMOGENIZER_DATABASE
              valueFrom: {secretKeyRef: {name: homogenizer-database, key: url}}
            - {name: HOMOGENIZER_LOG_JSON, value: "true"}
          resources:
            requests: {cpu: 50m, memory: 64Mi}
            limits: {memory: 256Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
