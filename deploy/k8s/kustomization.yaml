# kubectl apply -k deploy/k8s   (after creating the two Secrets of secret.example.yaml)
# Set the image you pushed: kustomize edit set image homogenizer=REGISTRY/homogenizer:TAG
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - migrate-job.yaml
  - api.yaml
  - worker.yaml
  - hpa.yaml
images:
  - name: homogenizer
    newTag: 0.1.0
