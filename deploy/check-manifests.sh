#!/usr/bin/env bash
# The deployment files' test (run by .ci/run):
#  1. validates every deploy/k8s/*.yaml against the Kubernetes JSON schemas of each
#     version in I2S_K8S_VERSIONS, in strict mode (unknown fields are errors), with the
#     PyPI package kubernetes-validate; a resource whose kind has no schema fails too;
#  2. asserts the hardening properties of deploy/k8s, docker-compose.yml and the
#     Dockerfile (deploy/check-hardening.py: non-root user, read-only root, probes,
#     limits, pinned images, NetworkPolicies, compose ports on 127.0.0.1, …);
# kubernetes-validate and PyYAML are installed into a venv under the user's cache
# (I2S_CHECK_VENV overrides the path); that needs python3 with venv and PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."

KV_VERSION=1.37.0 # kubernetes-validate release; it carries schemas for 1.25 … 1.37
# The oldest version the manifests support (native gRPC probes are GA since 1.27, CronJob
# timeZone since 1.27) and a recent one.
K8S_VERSIONS=${I2S_K8S_VERSIONS:-"1.30.0 1.35.0"}
venv=${I2S_CHECK_VENV:-${XDG_CACHE_HOME:-${HOME:-/tmp}/.cache}/i2s-sweep/check-manifests-venv-$KV_VERSION}

have_tools() {
  "$venv/bin/python" -c 'import yaml, kubernetes_validate' 2>/dev/null \
    && [[ "$("$venv/bin/kubernetes-validate" --version 2>/dev/null)" == *"$KV_VERSION"* ]]
}
if ! have_tools; then
  echo "check-manifests: installing kubernetes-validate==$KV_VERSION into $venv"
  if ! python3 -m venv "$venv"; then
    echo "check-manifests: FAILED to create a Python venv at $venv (need python3 with the venv module)" >&2
    exit 1
  fi
  if ! "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
      "kubernetes-validate==$KV_VERSION" PyYAML; then
    echo "check-manifests: FAILED to install kubernetes-validate==$KV_VERSION from PyPI;" \
      "the manifests were NOT validated (is PyPI reachable?)" >&2
    exit 1
  fi
  have_tools || { echo "check-manifests: kubernetes-validate unusable in $venv" >&2; exit 1; }
fi

shopt -s nullglob
manifests=(deploy/k8s/*.yaml)
if ((${#manifests[@]} == 0)); then
  echo "check-manifests: no deploy/k8s/*.yaml found" >&2
  exit 1
fi

status=0
for v in $K8S_VERSIONS; do
  echo "== schema validation (strict) against Kubernetes $v: ${manifests[*]}"
  set +e
  out=$("$venv/bin/kubernetes-validate" --strict -k "$v" "${manifests[@]}" 2>&1)
  rc=$?
  set -e
  printf '%s\n' "$out"
  # Exit code 0 with a WARN means a resource was not checked (e.g. no schema for its kind).
  if ((rc != 0)) || grep -qE '^(ERROR|WARN)' <<<"$out"; then
    echo "check-manifests: schema validation FAILED for Kubernetes $v" >&2
    status=1
  fi
done

echo
echo "== hardening assertions (deploy/check-hardening.py)"
"$venv/bin/python" deploy/check-hardening.py . || status=1

echo
if ((status == 0)); then
  echo "check-manifests: OK (${#manifests[@]} manifest files, Kubernetes $K8S_VERSIONS, hardening of k8s, compose and Dockerfile)"
else
  echo "check-manifests: FAILED" >&2
fi
exit "$status"
