# The ingest service. Its staging directory is one process's disk (a lock enforces it), so this
# Deployment has one replica, a volume that outlives the pod, and the Recreate strategy (the old
# pod stops before the new one takes the volume). More replicas come with stateless ingest
# (issue 19).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: ingest-staging
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-ingest
    app.kubernetes.io/part-of: visc-fleet
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 200Gi
---
# Prometheus scrapes /metrics here; the probes below use /healthz and /readyz on the same port.
apiVersion: v1
kind: Service
metadata:
  name: ingest-metrics
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-ingest
    app.kubernetes.io/part-of: visc-fleet
spec:
  selector:
    app.kubernetes.io/name: visc-ingest
  ports:
    - name: metrics
      port: 9464
      targetPort: metrics
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ingest
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-ingest
    app.kubernetes.io/part-of: visc-fleet
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: visc-ingest
  template:
    metadata:
      labels:
        app.kubernetes.io/name: visc-ingest
        app.kubernetes.io/part-of: visc-fleet
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # A commit in progress is finished by the vehicle sending it again; 60 s lets most end.
      terminationGracePeriodSeconds: 60
      containers:
        - name: ingest
          image: visc-fleet:0.1.0
          args: ["ingest"]
          envFrom:
            - configMapRef:
                name: visc-backend
            - configMapRef:
                name: visc-zenoh-client
          env:
            - name: VISC_INGEST__REPLY_KEY
              value: /etc/visc/keys/ingest.key
            - name: VISC_INGEST__METRICS_PORT
              value: "9464"
            - name: VISC_INGEST__METRICS_HOST
              value: 0.0.0.0
          ports:
            - name: metrics
              containerPort: 9464
          livenessProbe:
            httpGet:
              path: /healthz
              port: metrics
            initialDelaySeconds: 10
            periodSeconds: 20
            failureThreshold: 3
          readinessProbe:
            httpGet:
              path: /readyz
              port: metrics
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            httpGet:
              path: /healthz
              port: metrics
            periodSeconds: 5
            failureThreshold: 60
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: settings
              mountPath: /etc/visc/settings
              readOnly: true
            - name: zenoh
              mountPath: /etc/visc/zenoh
              readOnly: true
            - name: keys
              mountPath: /etc/visc/keys
              readOnly: true
            - name: staging
              mountPath: /var/lib/visc
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: settings
          secret:
            secretName: visc-settings
            defaultMode: 0440
        - name: zenoh
          secret:
            secretName: visc-zenoh-ingest
            defaultMode: 0440
            items:
              - key: client.json5
                path: client.json5
              - key: ca.crt
                path: tls/ca.crt
        - name: keys
          secret:
            secretName: visc-ingest-key
            defaultMode: 0440
        - name: staging
          persistentVolumeClaim:
            claimName: ingest-staging
        - name: tmp
          emptyDir: {}
