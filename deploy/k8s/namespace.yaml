apiVersion: v1
kind: Namespace
metadata:
  name: visc
  labels:
    app.kubernetes.io/part-of: visc-fleet
