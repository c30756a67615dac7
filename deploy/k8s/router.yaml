# The Zenoh router: TLS, user/password authentication and the per-vehicle ACL, from the
# visc-router Secret (deploy/k8s/create-secrets.sh). One replica; a mesh of several routers
# needs each router's own credentials and connect list (deploy/zenoh/README.md).
apiVersion: v1
kind: Service
metadata:
  name: router
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-router
    app.kubernetes.io/part-of: visc-fleet
spec:
  selector:
    app.kubernetes.io/name: visc-router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
---
# Vehicles reach the router from outside the cluster: a load balancer on 7447 (TLS passes
# through; the certificate must name the address vehicles connect to).
apiVersion: v1
kind: Service
metadata:
  name: router-public
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-router
    app.kubernetes.io/part-of: visc-fleet
spec:
  type: LoadBalancer
  externalTrafficPolicy: Local
  selector:
    app.kubernetes.io/name: visc-router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
---
# The StatefulSet's governing (headless) Service: a stable name per router, router-0.router-mesh.
apiVersion: v1
kind: Service
metadata:
  name: router-mesh
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-router
    app.kubernetes.io/part-of: visc-fleet
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: visc-router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: router
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-router
    app.kubernetes.io/part-of: visc-fleet
spec:
  serviceName: router-mesh
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: visc-router
  template:
    metadata:
      labels:
        app.kubernetes.io/name: visc-router
        app.kubernetes.io/part-of: visc-fleet
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      terminationGracePeriodSeconds: 30
      containers:
        - name: router
          image: visc-fleet:0.1.0
          args: ["router", "--zenoh-config", "/etc/visc/zenoh/router.json5"]
          env:
            - name: VISC_DATA_DIR
              value: /var/lib/visc
            - name: VISC_LOG_FORMAT
              value: json
          ports:
            - name: zenoh
              containerPort: 7447
          # The router has no HTTP endpoint: alive and ready while it accepts connections.
          livenessProbe:
            tcpSocket:
              port: zenoh
            initialDelaySeconds: 10
            periodSeconds: 20
          readinessProbe:
            tcpSocket:
              port: zenoh
            periodSeconds: 10
          resources:
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: zenoh
              mountPath: /etc/visc/zenoh
              readOnly: true
            - name: data
              mountPath: /var/lib/visc
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: zenoh
          secret:
            secretName: visc-router
            defaultMode: 0440
            items:
              - key: router.json5
                path: router.json5
              - key: users.txt
                path: users.txt
              - key: router.crt
                path: tls/router.crt
              - key: router.key
                path: tls/router.key
              - key: ca.crt
                path: tls/ca.crt
        - name: data
          emptyDir: {}
        - name: tmp
          emptyDir: {}
