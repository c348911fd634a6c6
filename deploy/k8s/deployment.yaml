apiVersion: apps/v1
kind: Deployment
metadata:
  name: cambiumd
  labels:
    app.kubernetes.io/name: cambiumd
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: cambiumd
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: cambiumd
      annotations:
        # /metrics is served on its own port (--metrics-listen), which the Service does not
        # expose and the NetworkPolicy opens to pods only (network-policy.yaml); on the API
        # port it is 404.
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 150   # > --time-budget: requests in flight finish
      automountServiceAccountToken: false  # cambiumd never calls the Kubernetes API
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        runAsGroup: 999
        fsGroup: 999
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: cambiumd
          image: cambium
          # PID 1 is cambiumd's supervisor: it owns the socket and restarts a crashed or
          # hung serving process inside the pod (the emptyDir caches survive); SIGTERM
          # reaches it alone and is forwarded once (docs/operations.md, "Process model").
          # The liveness probe covers what it cannot: the whole pod wedged.
          args: ["--listen", "0.0.0.0:8080", "--metrics-listen", "0.0.0.0:9090"]
          ports:
            - containerPort: 8080
              name: http
            - containerPort: 9090
              name: metrics
          # The root filesystem is read-only: cambiumd writes only to the volumes below
          # (the asset cache, its operations folder and the PoCL kernel cache under
          # /var/cache/cambium; /tmp).
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            privileged: false
            capabilities:
              drop: ["ALL"]
            seccompProfile:
              type: RuntimeDefault
          env:
            - name: CAMBIUM_REDIS
              value: redis://redis:6379
            # The password Redis wants (redis.yaml), from the Secret mounted below.
            - name: CAMBIUM_REDIS_PASSWORD_FILE
              value: /run/secrets/redis/password
            # Shared blobs are signed with this secret (HMAC-SHA256), the same on every
            # replica: a writer to Redis without it cannot plant assets.
            - name: CAMBIUM_REDIS_SECRET_FILE
              value: /run/secrets/redis/blob-secret
            - name: CAMBIUM_REPLICA
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: CAMBIUM_CACHE_DIR
              value: /var/cache/cambium/assets
            - name: CAMBIUM_OPERATIONS_DIR
              value: /var/cache/cambium/operations
            - name: CAMBIUM_CACHE_DISK_BYTES
              value: 8GiB
            # PoCL starts one worker thread per hardware thread and does not read the
            # container's CPU quota: give it the CPU limit (rounded up to whole CPUs).
            - name: POCL_MAX_PTHREAD_COUNT
              valueFrom:
                resourceFieldRef:
                  containerName: cambiumd
                  resource: limits.cpu
                  divisor: "1"
            # Per-pod PoCL kernel cache (an emptyDir: compiled once per pod start).
            - name: POCL_CACHE_DIR
              value: /var/cache/cambium/pocl
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
            limits:
              cpu: "2"
              memory: 6Gi
          volumeMounts:
            - name: cache
              mountPath: /var/cache/cambium
            - name: tmp
              mountPath: /tmp
            - name: redis-auth
              mountPath: /run/secrets/redis
              readOnly: true
          # Kernels build at start (about a second from an empty PoCL cache).
          startupProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
      volumes:
        - name: cache
          emptyDir:
            sizeLimit: 10Gi
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
        - name: redis-auth
          secret:
            secretName: redis-auth
            defaultMode: 0440
            items:
              - key: password
                path: password
              - key: blob-secret
                path: blob-secret
