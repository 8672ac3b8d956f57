# The Zenoh router every service connects to as a client (CNAV_ZENOH_CONNECT=tcp/router:7447).
# A StatefulSet of one: a stable pod name (router-0) and DNS entry through the headless Service, and never
# two routers at once during a rollout (the services would split between them). It keeps no data.
apiVersion: v1
kind: Service
metadata:
  name: router
  labels:
    app.kubernetes.io/name: router
spec:
  selector:
    app.kubernetes.io/name: router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
---
# Governing Service of the StatefulSet: router-0.router-headless resolves to the pod itself.
apiVersion: v1
kind: Service
metadata:
  name: router-headless
  labels:
    app.kubernetes.io/name: router
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: router
  labels:
    app.kubernetes.io/name: router
spec:
  serviceName: router-headless
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: router
  template:
    metadata:
      labels:
        app.kubernetes.io/name: router
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      terminationGracePeriodSeconds: 10
      containers:
        - name: router
          image: contextnav
          imagePullPolicy: IfNotPresent
          command: ["contextnav", "serve", "router"]
          env:
            - name: CNAV_ROUTER_HOST
              value: 0.0.0.0
            - name: CNAV_ROUTER_PORT
              value: "7447"
            - name: CNAV_ROUTER_CONFIG_FILE
              value: /etc/contextnav/zenoh-router.json5
            - name: CNAV_LOG_LEVEL
              value: INFO
          ports:
            - name: zenoh
              containerPort: 7447
          # The router has no HTTP side: a TCP connect to its listener, as in docker-compose.yml.
          readinessProbe:
            tcpSocket:
              port: zenoh
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            tcpSocket:
              port: zenoh
            periodSeconds: 10
            failureThreshold: 6
          # Peak RSS 216 MiB, 3.0 s CPU over a 3-episode run (docs/deploy-kubernetes.md, "Requests and limits").
          resources:
            requests:
              cpu: 100m
              memory: 256Mi
            limits:
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/contextnav/zenoh-router.json5
              subPath: zenoh-router.json5
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: zenoh-router-config
