# Cambium on Kubernetes: kubectl apply -k deploy/k8s (renders with kubectl kustomize).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: cambium
labels:
  - pairs:
      app.kubernetes.io/part-of: cambium
    includeSelectors: false
resources:
  - namespace.yaml
  - redis.yaml
  - network-policy.yaml
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - batch-job.yaml
# Pinned images (never "latest"): cambium at the project's version (CMakeLists.txt
# project(VERSION); build it with deploy/docker/Dockerfile and push it under this tag),
# Redis at the tag in redis.yaml.
images:
  - name: cambium
    newName: registry.example.com/cambium
    newTag: "0.1.0"
configMapGenerator:
  - name: cambium-forests
    files:
      - forests/forest-0.json
      - forests/forest-1.json
