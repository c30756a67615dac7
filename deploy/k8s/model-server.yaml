# `visc model serve`: the vehicles' manifest and blob queries, as the router ACL's trainer user.
apiVersion: v1
kind: Service
metadata:
  name: model-server-metrics
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-model-server
    app.kubernetes.io/part-of: visc-fleet
spec:
  selector:
    app.kubernetes.io/name: visc-model-server
  ports:
    - name: metrics
      port: 9466
      targetPort: metrics
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: model-server
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-model-server
    app.kubernetes.io/part-of: visc-fleet
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: visc-model-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: visc-model-server
        app.kubernetes.io/part-of: visc-fleet
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9466"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: model-server
          image: visc-fleet:0.1.0
          args: ["model", "serve"]
          envFrom:
            - configMapRef:
                name: visc-backend
            - configMapRef:
                name: visc-zenoh-client
          env:
            - name: VISC_MODEL_SERVER__METRICS_PORT
              value: "9466"
            - name: VISC_MODEL_SERVER__METRICS_HOST
              value: 0.0.0.0
          ports:
            - name: metrics
              containerPort: 9466
          livenessProbe:
            httpGet:
              path: /healthz
              port: metrics
            initialDelaySeconds: 10
            periodSeconds: 20
          readinessProbe:
            httpGet:
              path: /readyz
              port: metrics
            periodSeconds: 10
          resources:
            requests:
              cpu: 250m
              memory: 512Mi
            limits:
              memory: 2Gi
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
            - name: data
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
            secretName: visc-zenoh-trainer
            defaultMode: 0440
            items:
              - key: client.json5
                path: client.json5
              - key: ca.crt
                path: tls/ca.crt
        - name: data
          emptyDir: {}
        - name: tmp
          emptyDir: {}
