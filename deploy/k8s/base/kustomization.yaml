# Context-Nav on Kubernetes: the Zenoh router (StatefulSet) and the five services (Deployments), one image.
# Not applied on its own: an overlay picks the perception backend (overlays/gpu: the real models on an
# NVIDIA GPU node; overlays/cpu: the simulator's ground-truth `sim` backend). See
# docs/deploy-kubernetes.md.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: contextnav
labels:
  - pairs:
      app.kubernetes.io/part-of: contextnav
    includeSelectors: false
resources:
  - namespace.yaml
  - router.yaml
  - sim.yaml
  - llm-parser.yaml
  - perception.yaml
  - mapping.yaml
  - planner.yaml
configMapGenerator:
  # The environment every service shares (deploy/contextnav.env less the token, which is a Secret).
  - name: contextnav-env
    envs: [contextnav.env]
  # A copy of deploy/zenoh-router.json5 (kustomize reads no file above this folder); a test keeps them equal.
  - name: zenoh-router-config
    files: [zenoh-router.json5]
images:
  - name: contextnav
    newTag: latest
