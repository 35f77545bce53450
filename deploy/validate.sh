#!/usr/bin/env bash
# Schema-validates deploy/ without Docker or a cluster: the Kubernetes manifests against the
# API schemas of a Kubernetes release (kubernetes-validate, strict: unknown fields fail), the
# compose file against the Compose specification (check-jsonschema's vendored schema).
# Installs both into a virtualenv under target/ on first use (PyPI).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/../target/deploy-venv"
k8s_version="${K8S_VERSION:-1.31.0}"
if [ ! -x "$venv/bin/kubernetes-validate" ] || [ ! -x "$venv/bin/check-jsonschema" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet "kubernetes-validate==1.37.0" "check-jsonschema==0.39.0"
fi
cd "$here/k8s"
"$venv/bin/kubernetes-validate" --strict -k "$k8s_version" \
  configmap.yaml secret.yaml deployment.yaml service.yaml hpa.yaml pdb.yaml
cd "$here"
"$venv/bin/check-jsonschema" --builtin-schema vendor.compose-spec compose.yaml
echo "deploy/: all manifests valid (Kubernetes $k8s_version schemas, Compose specification)"
