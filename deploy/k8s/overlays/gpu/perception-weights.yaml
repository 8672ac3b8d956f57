# The model weights, laid out as deploy/weights/ is for compose (docs/deploy-docker.md):
# grounding-dino/, sam/, rt-detr/, qwen2.5-vl/, clip/, goal-clip.pt. Mounted read-only at /weights.
# The namespace is its own: the base's `namespace:` does not reach an overlay's resources.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: perception-weights
  namespace: contextnav
  labels:
    app.kubernetes.io/name: perception
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 50Gi
