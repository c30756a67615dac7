#!/usr/bin/env bash
# Creates (or updates) the Kubernetes Secrets of a VISC Fleet backend from the folder that
# deploy/compose/make-secrets.sh made (run it with PUBLIC_HOST set to the address vehicles use,
# and edit that folder's visc.toml: the catalog URL of your PostgreSQL, the S3 keys).
#
#   deploy/k8s/create-secrets.sh [SECRETS_DIR]      # default deploy/compose/secrets
set -euo pipefail
dir=${1:-deploy/compose/secrets}
ns=${NAMESPACE:-visc}
z=$dir/zenoh
apply() { kubectl -n "$ns" create secret generic "$@" --dry-run=client -o yaml | kubectl apply -f -; }
apply visc-settings --from-file=visc.toml="$dir/visc.toml"
apply visc-router --from-file=router.json5="$z/router.json5" --from-file=users.txt="$z/users.txt" \
  --from-file=router.crt="$z/tls/router.crt" --from-file=router.key="$z/tls/router.key" \
  --from-file=ca.crt="$z/tls/ca.crt"
apply visc-zenoh-ingest --from-file=client.json5="$z/clients/ingest.json5" --from-file=ca.crt="$z/tls/ca.crt"
apply visc-zenoh-trainer --from-file=client.json5="$z/clients/trainer.json5" --from-file=ca.crt="$z/tls/ca.crt"
apply visc-ingest-key --from-file=ingest.key="$dir/ingest.key"
apply visc-model-key --from-file=model.key="$dir/model.key"
