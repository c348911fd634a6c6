# Who may connect to what (the cluster's CNI must enforce NetworkPolicy):
#  - Redis: only cambiumd pods, on 6379. The batch Job talks HTTP to cambiumd, never to
#    Redis, so it gets no way in.
#  - cambiumd: the API (8080) from anywhere the Service is exposed to; the metrics port
#    (9090, not in the Service) from pods of the cluster only (a Prometheus in any
#    namespace), never from outside the pod network.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: redis
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: redis
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: cambiumd
      ports:
        - protocol: TCP
          port: 6379
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: cambiumd
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: cambiumd
  policyTypes: ["Ingress"]
  ingress:
    - ports:
        - protocol: TCP
          port: 8080
    - from:
        - namespaceSelector: {}
      ports:
        - protocol: TCP
          port: 9090
