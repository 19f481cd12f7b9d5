#!/usr/bin/env bash
# Creates the credentials the deployment needs, in a new folder (default deploy/secrets,
# which deploy/.gitignore and deploy/Dockerfile.dockerignore exclude):
#   ca.crt ca.key                 a private CA (keep ca.key offline once certs are issued)
#   coordinator.crt/.key          server certificate (TLS on 7070), serverAuth
#   worker.crt/.key client.crt/.key  client certificates for mTLS (--client-ca), clientAuth
#   tokens                        the coordinator's token file: `worker <t>` and `client <t>`
#   worker.token client.token     what workers / clients read (I2S_TOKEN_FILE)
# and prints the `kubectl create secret` commands for deploy/k8s.
#
#   deploy/make-secrets.sh [DIR]            I2S_NAMESPACE=i2s-sweep (for the cert's names)
#
# Needs openssl. Refuses to overwrite an existing DIR (it would replace the CA).
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-deploy/secrets}
ns=${I2S_NAMESPACE:-i2s-sweep}
days=${I2S_CERT_DAYS:-365}

command -v openssl >/dev/null || { echo "make-secrets: openssl not found" >&2; exit 1; }
if [[ -e "$dir" ]]; then
  echo "make-secrets: $dir exists; remove it or give another folder" >&2
  exit 1
fi
umask 077
mkdir -p "$dir"
chmod 0700 "$dir"

# ECDSA P-256 keys in PKCS#8 PEM (rustls reads them).
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

key "$dir/ca.key"
openssl req -x509 -new -key "$dir/ca.key" -sha256 -days $((days * 5)) \
  -subj "/CN=i2s-sweep CA" \
  -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
  -addext "keyUsage=critical,keyCertSign,cRLSign" \
  -addext "subjectKeyIdentifier=hash" \
  -out "$dir/ca.crt"

# issue NAME CN EKU SAN
issue() {
  key "$dir/$1.key"
  openssl req -new -key "$dir/$1.key" -subj "/CN=$2" -out "$dir/$1.csr"
  printf '%s\n' \
    "basicConstraints=critical,CA:FALSE" \
    "keyUsage=critical,digitalSignature" \
    "extendedKeyUsage=$3" \
    "subjectAltName=$4" \
    "authorityKeyIdentifier=keyid" >"$dir/$1.ext"
  openssl x509 -req -in "$dir/$1.csr" -CA "$dir/ca.crt" -CAkey "$dir/ca.key" \
    -CAcreateserial -sha256 -days "$days" -extfile "$dir/$1.ext" -out "$dir/$1.crt" 2>/dev/null
  rm -f "$dir/$1.csr" "$dir/$1.ext"
}
# Names the coordinator is reached by: the Kubernetes Service (short and qualified), the
# compose service, and localhost (kubectl port-forward, the compose port on 127.0.0.1).
svc=i2s-coordinator
issue coordinator "$svc" serverAuth \
  "DNS:$svc,DNS:$svc.$ns,DNS:$svc.$ns.svc,DNS:$svc.$ns.svc.cluster.local,DNS:coordinator,DNS:localhost,IP:127.0.0.1"
issue worker i2s-worker clientAuth "DNS:i2s-worker"
issue client i2s-client clientAuth "DNS:i2s-client"
rm -f "$dir/ca.srl"

wt=$(openssl rand -hex 32)
ct=$(openssl rand -hex 32)
printf 'worker %s\nclient %s\n' "$wt" "$ct" >"$dir/tokens"
printf 'worker %s\n' "$wt" >"$dir/worker.token"
printf 'client %s\n' "$ct" >"$dir/client.token"

# docker compose bind-mounts these files into containers that run as uid 10001, so that
# uid must be able to read them. Run as root, the script gives them to 10001 (mode 0400);
# otherwise they are 0644 inside a 0700 folder that keeps other users of this machine out.
# The CA key is needed by no container and stays 0600. (Kubernetes copies the contents
# into Secrets; the pods mount them 0440 with group 10001.)
uid=${I2S_UID:-10001}
readable=("$dir"/*.crt "$dir"/tokens "$dir"/*.token "$dir"/coordinator.key "$dir"/worker.key "$dir"/client.key)
if [[ $(id -u) == 0 ]]; then
  chown "$uid:$uid" "${readable[@]}"
  chmod 0400 "${readable[@]}"
else
  chmod 0644 "${readable[@]}"
fi
openssl verify -CAfile "$dir/ca.crt" "$dir/coordinator.crt" "$dir/worker.crt" "$dir/client.crt" >/dev/null

echo "wrote $dir: $(cd "$dir" && ls | tr '\n' ' ')"
cat <<EOF

For Kubernetes (namespace $ns):
  kubectl create namespace $ns
  kubectl -n $ns create secret generic i2s-coordinator-tokens --from-file=tokens=$dir/tokens
  kubectl -n $ns create secret generic i2s-coordinator-tls --type=kubernetes.io/tls \\
    --from-file=tls.crt=$dir/coordinator.crt --from-file=tls.key=$dir/coordinator.key --from-file=ca.crt=$dir/ca.crt
  kubectl -n $ns create secret generic i2s-worker-token --from-file=token=$dir/worker.token
  kubectl -n $ns create secret generic i2s-worker-tls --type=kubernetes.io/tls \\
    --from-file=tls.crt=$dir/worker.crt --from-file=tls.key=$dir/worker.key --from-file=ca.crt=$dir/ca.crt
  kubectl -n $ns create secret generic i2s-client-token --from-file=token=$dir/client.token
  kubectl -n $ns create secret generic i2s-client-tls --type=kubernetes.io/tls \\
    --from-file=tls.crt=$dir/client.crt --from-file=tls.key=$dir/client.key --from-file=ca.crt=$dir/ca.crt
Then move $dir/ca.key somewhere offline.
EOF
