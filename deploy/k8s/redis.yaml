# The shared tier: one Redis with a memory bound and LRU eviction over all keys (the
# cache's blobs are all evictable; leases are short-lived keys with a TTL). Replace it
# with an external Redis by pointing CAMBIUM_REDIS at it and removing this file from
# kustomization.yaml.
#
# It wants a password (requirepass), the key "password" of the Secret redis-auth, which
# the operator creates before applying (docs/operations.md, "Kubernetes"):
#   kubectl -n cambium create secret generic redis-auth --from-literal=password="$(openssl rand -hex 32)" \
#     --from-literal=blob-secret="$(openssl rand -hex 32)"
# cambiumd reads the same key from a file (--redis-password-file), and "blob-secret" to
# sign the shared blobs (--redis-secret-file; Redis never sees it). The password reaches
# redis-server through a configuration file written at start into an in-memory emptyDir,
# never its command line. network-policy.yaml lets only cambiumd pods connect.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: redis
  labels:
    app.kubernetes.io/name: redis
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: redis
  template:
    metadata:
      labels:
        app.kubernetes.io/name: redis
    spec:
      automountServiceAccountToken: false
      # The redis image's own user (uid/gid 999); its entrypoint is bypassed (command).
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        runAsGroup: 999
        fsGroup: 999
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: redis
          image: redis:7.0.15-bookworm   # Debian 12's Redis release (7.0.15), on Debian 12
          command: ["/bin/sh", "-c"]
          args:
            - umask 077 &&
              printf 'requirepass %s\n' "$(cat /run/secrets/redis/password)" > /run/redis/auth.conf &&
              exec redis-server /run/redis/auth.conf --maxmemory 3gb --maxmemory-policy allkeys-lru
              --save "" --appendonly no --dir /data
          ports:
            - containerPort: 6379
              name: redis
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            privileged: false
            capabilities:
              drop: ["ALL"]
            seccompProfile:
              type: RuntimeDefault
          resources:
            requests:
              cpu: 500m
              memory: 3584Mi
            limits:
              memory: 3584Mi
          volumeMounts:
            - name: data
              mountPath: /data
            - name: run
              mountPath: /run/redis
            - name: tmp
              mountPath: /tmp
            - name: redis-auth
              mountPath: /run/secrets/redis
              readOnly: true
          readinessProbe:
            exec:
              command: ["/bin/sh", "-c", "REDISCLI_AUTH=\"$(cat /run/secrets/redis/password)\" redis-cli ping | grep -q PONG"]
            periodSeconds: 5
          livenessProbe:
            tcpSocket:
              port: redis
            periodSeconds: 10
      volumes:
        - name: data       # redis-server's working folder (nothing is persisted)
          emptyDir:
            sizeLimit: 64Mi
        - name: run        # the generated auth.conf, in memory
          emptyDir:
            medium: Memory
            sizeLimit: 1Mi
        - name: tmp
          emptyDir:
            sizeLimit: 16Mi
        - name: redis-auth
          secret:
            secretName: redis-auth
            defaultMode: 0440
            items:
              - key: password
                path: password
---
apiVersion: v1
kind: Service
metadata:
  name: redis
spec:
  selector:
    app.kubernetes.io/name: redis
  ports:
    - name: redis
      port: 6379
      targetPort: redis
