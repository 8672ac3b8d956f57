# A benchmark across a cluster: an Indexed Job whose pod K runs shard K of N of the episodes
# (`contextnav run --shard K/N`, K = $JOB_COMPLETION_INDEX), each pod with its own whole stack on loopback
# (`contextnav run` starts router + five services in the pod), so shards share nothing but the results
# volume. Independent of the overlays: it needs only the image.
#   kubectl apply -k deploy/k8s/bench
# Change the run with a patch of bench-job.yaml (BENCH_* variables; BENCH_SHARDS must equal completions).
# Results: one file per shard on the PVC bench-results; docs/deploy-kubernetes.md, "A benchmark across a cluster", merges them.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: contextnav
labels:
  - pairs:
      app.kubernetes.io/part-of: contextnav
    includeSelectors: false
resources:
  - bench-results.yaml
  - bench-job.yaml
images:
  - name: contextnav
    newTag: latest
