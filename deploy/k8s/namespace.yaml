# The namespace every object in deploy/k8s lives in. Pod Security Admission enforces the
# `restricted` profile: the pods here comply (non-root, no privilege escalation, all
# capabilities dropped, RuntimeDefault seccomp), and anything less hardened is refused.
# Apply it first, then create the Secrets (deploy/make-secrets.sh prints the commands),
# then the rest:  kubectl apply -f deploy/k8s/namespace.yaml && … && kubectl apply -f deploy/k8s/
apiVersion: v1
kind: Namespace
metadata:
  name: i2s-sweep
  labels:
    pod-security.kubernetes.io/enforce: restricted
    pod-security.kubernetes.io/enforce-version: latest
    pod-security.kubernetes.io/warn: restricted
    pod-security.kubernetes.io/audit: restricted
