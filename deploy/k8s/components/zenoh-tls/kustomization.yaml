# TLS with mutual authentication and access control by certificate name on the bus: the router runs
# deploy/zenoh-router-secure.json5, the design tests/e2e/test_multihost.py runs across hosts. Add it to an
# overlay:
#   components: [../../components/zenoh-tls]
# Identities (the CN of each service's certificate, matched by the router's access-control subjects):
#   perception, mapping -> gpu-host      planner, llm-parser -> control-host     (the whole cnav/** space)
#   sim                 -> robot0        (the robot it stands in for: its own frames, truth, episodes and
#                                         actions only; it can serve no other robot)
# It needs Secrets that are never in git (docs/deploy-kubernetes.md, "TLS on the bus"; `deploy/make-certs.sh k8s
# DIR` makes the key pairs):
#   zenoh-router-tls   ca.pem, router.pem, router-key.pem    (the router)
#   zenoh-client-NAME  ca.pem, client.pem, client-key.pem    (one per service NAME: sim, llm-parser,
#                                                            perception, mapping, planner)
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component
configMapGenerator:
  # The namespace is named on each generator: the base's `namespace:` does not reach a component's
  # generators, and a ConfigMap outside contextnav would leave the references below unresolved (kustomize
  # then keeps the name without its hash suffix, and the pods wait for a ConfigMap that never comes).
  # A byte-identical copy of deploy/zenoh-router-secure.json5: kustomize refuses files above this folder
  # (and symlinks that lead there); tests/contract/test_k8s_manifests.py keeps the two equal.
  - name: zenoh-router-secure-config
    namespace: contextnav
    files: [zenoh-router-secure.json5]
  # The same client config for every service; what differs (the key pair) is each one's Secret.
  - name: zenoh-client-config
    namespace: contextnav
    files: [config.json5=zenoh-client.json5]
  # The services connect to the router's TLS listener.
  - name: contextnav-env
    behavior: merge
    literals:
      - CNAV_ZENOH_CONNECT=tls/router:7448
patches:
  - path: router-tls.yaml
  - path: clients-tls.yaml
  # The router listens on 7448 (tls/0.0.0.0:7448 in the secure config) instead of 7447.
  - target: {kind: StatefulSet, name: router}
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/ports/0/containerPort
        value: 7448
  - target: {kind: Service, name: "router|router-headless"}
    patch: |-
      - op: replace
        path: /spec/ports/0/port
        value: 7448
