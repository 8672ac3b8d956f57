# Perception runs the real models (GroundingDINO, SAM, RT-DETR, Qwen2.5-VL, GOAL-CLIP) on one NVIDIA GPU
# of a GPU node pool; everything else runs on any node.
#   kubectl apply -k deploy/k8s/overlays/gpu
# Needs the NVIDIA device plugin (or GPU operator) on the pool, and the weights on the PVC
# perception-weights (docs/deploy-kubernetes.md, "Deploy").
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
  - perception-weights.yaml
patches:
  - path: perception-gpu.yaml
