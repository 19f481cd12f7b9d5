# Network access of the i2s-sweep pods (needs a CNI that enforces NetworkPolicy).
# Everything is denied unless allowed below:
#   workers/clients -> coordinator:7070 (TLS gRPC), workers/clients -> cluster DNS,
#   anyone -> coordinator:7071 (plaintext health service, for kubelet's probes).
# The coordinator and the backup job need no outgoing connections at all.
# Client pods (e.g. a Job running `coordinator submit`) carry the label
# `i2s-sweep/role: client`; `kubectl port-forward` reaches the pod through its loopback
# and is not subject to these rules.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: i2s-default-deny
  namespace: i2s-sweep
  labels:
    app.kubernetes.io/part-of: i2s-sweep
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/part-of: i2s-sweep
  policyTypes: ["Ingress", "Egress"]
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: i2s-coordinator-ingress
  namespace: i2s-sweep
  labels:
    app.kubernetes.io/part-of: i2s-sweep
spec:
  podSelector:
    matchLabels: { app: i2s-coordinator }
  policyTypes: ["Ingress"]
  ingress:
    # The API: only workers and clients of this namespace (they still need a token and a
    # client certificate).
    - from:
        - podSelector:
            matchExpressions:
              - { key: i2s-sweep/role, operator: In, values: ["worker", "client"] }
      ports:
        - { port: 7070, protocol: TCP }
    # The health port answers only grpc.health.v1 (SERVING or not). Most CNIs always
    # admit traffic from the pod's own node (the kubelet); this rule keeps probes working
    # on those that do not. Narrow it with an ipBlock of your node CIDR if you wish.
    - ports:
        - { port: 7071, protocol: TCP }
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: i2s-worker-egress
  namespace: i2s-sweep
  labels:
    app.kubernetes.io/part-of: i2s-sweep
spec:
  podSelector:
    matchExpressions:
      - { key: i2s-sweep/role, operator: In, values: ["worker", "client"] }
  policyTypes: ["Egress"]
  egress:
    - to:
        - podSelector:
            matchLabels: { app: i2s-coordinator }
      ports:
        - { port: 7070, protocol: TCP }
    # Cluster DNS, to resolve i2s-coordinator. CoreDNS/kube-dns pods carry
    # k8s-app=kube-dns on most distributions; with NodeLocal DNSCache add an ipBlock for
    # its address (usually 169.254.20.10/32).
    - to:
        - namespaceSelector:
            matchLabels: { kubernetes.io/metadata.name: kube-system }
          podSelector:
            matchLabels: { k8s-app: kube-dns }
      ports:
        - { port: 53, protocol: UDP }
        - { port: 53, protocol: TCP }
