#!/usr/bin/env bash
# Makes every secret of a VISC Fleet backend, once, in one folder laid out as /etc/visc is on the
# hosts and in the containers (default deploy/compose/secrets):
# the fleet CA and the router's certificate, the Zenoh users file, router config and one client
# config per identity (`visc router credentials`), the ingest's reply key and the model-signing
# key, the PostgreSQL and MinIO passwords, and visc.toml (the settings that are secrets). Files
# already there are kept (passwords, keys and certificates too), so adding a vehicle is: add it
# to VEHICLES and run this again, then restart the router. deploy/README.md walks through it.
#
#   VEHICLES="veh-0001 veh-0002" PUBLIC_HOST=fleet.example.com deploy/compose/make-secrets.sh [OUT]
#
# PUBLIC_HOST is the name vehicles reach the router by (it goes into the certificate and the
# client configs); VISC_ETC is where the files are on the hosts or in the containers (default
# /etc/visc, where compose.yaml and the Kubernetes manifests mount them); VISC the command.
set -euo pipefail
out=${1:-deploy/compose/secrets}
vehicles=${VEHICLES:-veh-0001 veh-0002}
public_host=${PUBLIC_HOST:-localhost}
etc=${VISC_ETC:-/etc/visc}
visc=${VISC:-visc}
umask 077
mkdir -p "$out/zenoh/tls"

# The fleet CA (ca.key: keep it offline once the certificates are made) and the router's
# certificate, naming the compose and Kubernetes service `router` (namespace visc), loopback
# and PUBLIC_HOST.
if [[ ! -f $out/zenoh/tls/ca.crt ]]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 3650 \
    -subj "/CN=visc-fleet-ca" -keyout "$out/zenoh/tls/ca.key" -out "$out/zenoh/tls/ca.crt" 2>/dev/null
fi
if [[ ! -f $out/zenoh/tls/router.crt ]]; then
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$public_host" \
    -keyout "$out/zenoh/tls/router.key" -out "$out/zenoh/tls/router.csr" 2>/dev/null
  sans="subjectAltName=DNS:router,DNS:router.visc.svc,DNS:router.visc.svc.cluster.local"
  sans="$sans,DNS:localhost,IP:127.0.0.1"
  if [[ $public_host =~ ^[0-9.]+$ || $public_host == *:* ]]; then
    sans="$sans,IP:$public_host"                      # an IPv4 or IPv6 address
  elif [[ $public_host != localhost ]]; then
    sans="$sans,DNS:$public_host"
  fi
  openssl x509 -req -in "$out/zenoh/tls/router.csr" -CA "$out/zenoh/tls/ca.crt" -CAkey "$out/zenoh/tls/ca.key" \
    -CAcreateserial -days 825 -extfile <(printf '%s\n' "$sans") -out "$out/zenoh/tls/router.crt" 2>/dev/null
  rm -f "$out/zenoh/tls/router.csr"
fi

# Zenoh: users (new passwords only for new identities), ACL, router config, client configs.
vehicle_args=()
for v in $vehicles; do vehicle_args+=(--vehicle "$v"); done
"$visc" router credentials --out "$out/zenoh" "${vehicle_args[@]}" \
  --endpoint "tls/$public_host:7447" --tls-dir "$etc/zenoh/tls" --users-path "$etc/zenoh/users.txt"

# Signing keys: the ingest signs its replies, the operator signs models (KEY.pub to vehicles).
[[ -f $out/ingest.key ]] || "$visc" ingest keygen --out "$out/ingest.key" >/dev/null
[[ -f $out/model.key ]] || "$visc" model keygen --out "$out/model.key" >/dev/null

# Passwords: the database role, MinIO's root user, the backend's S3 user.
for name in postgres-password minio-root-password s3-secret-key; do
  [[ -f $out/$name ]] || openssl rand -hex 24 | tr -d '\n' > "$out/$name"
done

# The settings that are secrets, for every backend role (VISC_CONFIG); the rest is environment.
if [[ ! -f $out/visc.toml ]]; then
  cat > "$out/visc.toml" <<TOML
# Secret settings of every VISC backend role (made by deploy/compose/make-secrets.sh).
[catalog]
url = "postgresql://visc:$(cat "$out/postgres-password")@postgres:5432/visc"

[store]
s3_access_key = "visc-backend"
s3_secret_key = "$(cat "$out/s3-secret-key")"
TOML
fi
echo "secrets in $out (router certificate for router, localhost, $public_host)"
