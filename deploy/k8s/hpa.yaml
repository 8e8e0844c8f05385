# Worker replicas follow the queue: the target is 2 queued jobs per worker
# (an External metric with an AverageValue target is divided by the current
# replica count). homogenizer_queue_depth is a gauge every node exports with
# the same value (it is counted in the database at scrape time), so the
# metrics adapter takes one series, e.g. for prometheus-adapter:
#
#   externalRules:
#     - seriesQuery: 'homogenizer_queue_depth'
#       metricsQuery: 'max(homogenizer_queue_depth)'
#       name: {as: homogenizer_queue_depth}
#       resources: {namespaced: false}
#
# Running jobs are not in the gauge: a worker busy with a long job and an
# empty queue is not scaled up, and a scale-down SIGTERMs a worker whose
# running job is then re-queued after its grace period (worker.yaml).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: homogenizer-worker
  labels: {app.kubernetes.io/name: homogenizer, app.kubernetes.io/component: worker}
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: homogenizer-worker}
  minReplicas: 1
  maxReplicas: 20
  metrics:
    - type: External
      external:
        metric: {name: homogenizer_queue_depth}
        target: {type: AverageValue, averageValue: "2"}
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - {type: Pods, value: 4, periodSeconds: 30}
    scaleDown:
      # slow: each scale-down may cut a running job short
      stabilizationWindowSeconds: 300
      policies:
        - {type: Pods, value: 1, periodSeconds: 60}
