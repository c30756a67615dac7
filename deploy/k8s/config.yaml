# Settings that are not secrets, as VISC_* environment (deploy/README.md). The secret ones
# (catalog URL with its password, S3 keys) are the visc-settings Secret's visc.toml, which
# VISC_CONFIG names; the environment wins over it.
apiVersion: v1
kind: ConfigMap
metadata:
  name: visc-backend
  namespace: visc
  labels:
    app.kubernetes.io/part-of: visc-fleet
data:
  VISC_CONFIG: /etc/visc/settings/visc.toml
  VISC_DATA_DIR: /var/lib/visc
  VISC_LOG_FORMAT: json
  VISC_STORE__BACKEND: s3
  VISC_STORE__S3_ENDPOINT: https://s3.eu-west-1.amazonaws.com
  VISC_STORE__S3_BUCKET: visc-fleet
  VISC_STORE__S3_REGION: eu-west-1
---
# The Zenoh client settings of the roles that talk to the router (ingest, model server); each
# mounts its own client.json5 (credentials) from its Secret.
apiVersion: v1
kind: ConfigMap
metadata:
  name: visc-zenoh-client
  namespace: visc
  labels:
    app.kubernetes.io/part-of: visc-fleet
data:
  VISC_ZENOH__MODE: client
  VISC_ZENOH__CONFIG_FILE: /etc/visc/zenoh/client.json5
  VISC_ZENOH__CONNECT: '["tls/router:7447"]'
