// Validates rendered Kubernetes manifests (a multi-document YAML file) against the
// Kubernetes API schemas of kubernetes-models (types, required fields, enums), then checks
// what issue 11 asks of them: probes on /readyz and /healthz, POCL_MAX_PTHREAD_COUNT from
// the CPU limit, a per-pod PoCL cache, the Service, HPA, PDB, Redis and an Indexed Job;
// and what issue 22 asks (hardening): every pod non-root with the RuntimeDefault seccomp
// profile, every container without privilege escalation, on a read-only root filesystem
// with its writable paths on volumes and all capabilities dropped; pinned images (a tag,
// never "latest"); Redis with a password from a Secret that cambiumd reads too; a
// NetworkPolicy letting only cambiumd reach Redis on 6379; /metrics on its own port,
// outside the Service and open to pods only.
// usage: node validate_k8s.mjs RENDERED.yaml [kustomization.yaml]
//   (the kustomization's images: when the files were not rendered by kustomize)
//   exit 0 valid, 1 invalid, 2 tools missing
import { readFileSync } from "node:fs";

let YAML, models = {};
try {
  YAML = await import("yaml");
} catch (e) {
  console.error("yaml not installed: " + e.message);
  process.exit(2);
}
const docs = YAML.parseAllDocuments(readFileSync(process.argv[2], "utf8")).map((d) => d.toJSON()).filter(Boolean);
let failures = 0;
const fail = (msg) => {
  console.log("FAIL " + msg);
  failures++;
};
for (const doc of docs) {
  const group = doc.apiVersion.includes("/") ? doc.apiVersion : doc.apiVersion;  // "apps/v1" or "v1"
  const path = "kubernetes-models/" + group;
  try {
    models[path] ??= await import(path);
  } catch (e) {
    console.error("kubernetes-models not installed or no " + path + ": " + e.message);
    process.exit(2);
  }
  const Kind = models[path][doc.kind];
  if (!Kind) {
    fail(`${doc.kind} ${doc.metadata?.name}: no schema for ${doc.apiVersion} ${doc.kind}`);
    continue;
  }
  try {
    new Kind(doc).validate();
    console.log(`ok   ${doc.apiVersion} ${doc.kind} ${doc.metadata?.namespace ?? "-"}/${doc.metadata.name}`);
  } catch (e) {
    fail(`${doc.kind} ${doc.metadata?.name}: ${e.message}`);
  }
}
const find = (kind, name) => docs.find((d) => d.kind === kind && (!name || d.metadata.name === name));
const kustomization = process.argv[3] ? YAML.parse(readFileSync(process.argv[3], "utf8")) : {};
const imageMap = Object.fromEntries((kustomization.images ?? []).map((i) => [i.name, i]));
const dep = find("Deployment", "cambiumd");
if (!dep) fail("no Deployment cambiumd");
else {
  const c = dep.spec.template.spec.containers[0];
  if (c.startupProbe?.httpGet?.path !== "/readyz") fail("startupProbe is not GET /readyz");
  if (c.readinessProbe?.httpGet?.path !== "/readyz") fail("readinessProbe is not GET /readyz");
  if (c.livenessProbe?.httpGet?.path !== "/healthz") fail("livenessProbe is not GET /healthz");
  const env = Object.fromEntries((c.env ?? []).map((e) => [e.name, e]));
  if (env.POCL_MAX_PTHREAD_COUNT?.valueFrom?.resourceFieldRef?.resource !== "limits.cpu")
    fail("POCL_MAX_PTHREAD_COUNT does not come from limits.cpu");
  if (!c.resources?.limits?.cpu) fail("no CPU limit for POCL_MAX_PTHREAD_COUNT to follow");
  const pocl = env.POCL_CACHE_DIR?.value;
  const mounts = (c.volumeMounts ?? []).map((m) => m.mountPath);
  if (!pocl || !mounts.some((m) => pocl.startsWith(m))) fail("POCL_CACHE_DIR is not on a per-pod volume");
  if (!env.CAMBIUM_REDIS?.value?.startsWith("redis://")) fail("CAMBIUM_REDIS not set");
}
for (const [kind, name] of [["Service", "cambiumd"], ["HorizontalPodAutoscaler", "cambiumd"], ["PodDisruptionBudget", "cambiumd"], ["Service", "redis"], ["Deployment", "redis"]])
  if (!find(kind, name)) fail(`no ${kind} ${name}`);
const job = find("Job");
if (!job || job.spec.completionMode !== "Indexed") fail("no Indexed Job");
if (find("HorizontalPodAutoscaler")?.spec.scaleTargetRef.name !== "cambiumd") fail("the HPA does not scale cambiumd");

// ---- hardening (issue 22)
const workloads = docs.filter((d) => ["Deployment", "StatefulSet", "DaemonSet", "Job"].includes(d.kind));
const under = (path, mounts) => mounts.some((m) => !m.readOnly && (path === m.mountPath || path.startsWith(m.mountPath + "/")));
for (const w of workloads) {
  const what = `${w.kind} ${w.metadata.name}`;
  const pod = w.spec.template.spec;
  const psc = pod.securityContext ?? {};
  for (const c of [...(pod.initContainers ?? []), ...pod.containers]) {
    const sc = c.securityContext ?? {};
    const where = `${what} container ${c.name}`;
    if (!(sc.runAsNonRoot ?? psc.runAsNonRoot)) fail(`${where}: runAsNonRoot is not set`);
    const uid = sc.runAsUser ?? psc.runAsUser;
    if (uid === 0) fail(`${where}: runs as uid 0`);
    if ((sc.seccompProfile ?? psc.seccompProfile)?.type !== "RuntimeDefault") fail(`${where}: no RuntimeDefault seccomp profile`);
    if (sc.allowPrivilegeEscalation !== false) fail(`${where}: allowPrivilegeEscalation is not false`);
    if (sc.privileged) fail(`${where}: privileged`);
    if (sc.readOnlyRootFilesystem !== true) fail(`${where}: readOnlyRootFilesystem is not true`);
    if (!(sc.capabilities?.drop ?? []).includes("ALL")) fail(`${where}: capabilities do not drop ALL`);
    if ((sc.capabilities?.add ?? []).length) fail(`${where}: adds capabilities ${sc.capabilities.add}`);
    // Images pinned: a tag (after the kustomization's images:) that is not "latest".
    let [ref, digest] = c.image.split("@");
    const slash = ref.lastIndexOf("/"), colon = ref.lastIndexOf(":");
    let name = colon > slash ? ref.slice(0, colon) : ref, tag = colon > slash ? ref.slice(colon + 1) : "";
    if (imageMap[name]) {
      tag = imageMap[name].newTag ?? tag;
      digest = imageMap[name].digest ?? digest;
    }
    if (!digest && (!tag || tag === "latest")) fail(`${where}: image ${c.image} is not pinned (tag "${tag || "latest"}")`);
    // Writable paths on volumes: /tmp always, and what the container names in its env.
    const mounts = c.volumeMounts ?? [];
    const env = Object.fromEntries((c.env ?? []).map((e) => [e.name, e.value]));
    const writable = ["/tmp"];
    for (const k of ["CAMBIUM_CACHE_DIR", "POCL_CACHE_DIR", "CAMBIUM_OPERATIONS_DIR"]) if (env[k]) writable.push(env[k]);
    for (const p of writable) if (!under(p, mounts)) fail(`${where}: ${p} is written but is not on a writable volume`);
  }
}
const depC = dep?.spec.template.spec.containers[0];
if (depC) {
  const env = Object.fromEntries((depC.env ?? []).map((e) => [e.name, e.value]));
  for (const k of ["CAMBIUM_CACHE_DIR", "POCL_CACHE_DIR", "CAMBIUM_OPERATIONS_DIR"]) if (!env[k]) fail(`cambiumd: ${k} is not set`);
}

// Redis: requirepass from a Secret, and cambiumd given the same Secret's key as a file.
const secretVolumes = (podSpec) =>
  Object.fromEntries((podSpec.volumes ?? []).filter((v) => v.secret).map((v) => [v.name, v.secret.secretName]));
const redis = find("Deployment", "redis");
let redisSecret;
if (redis) {
  const pod = redis.spec.template.spec, c = pod.containers[0];
  const line = [...(c.command ?? []), ...(c.args ?? [])].join(" ");
  if (!line.includes("requirepass")) fail("Redis is started without requirepass");
  const vols = secretVolumes(pod);
  const m = (c.volumeMounts ?? []).find((m) => vols[m.name] && line.includes(m.mountPath));
  if (!m) fail("Redis's password does not come from a mounted Secret");
  else redisSecret = vols[m.name];
  if (!/^redis:\d+\.\d+\.\d+/.test(c.image)) fail(`Redis image ${c.image} is not pinned to a release (redis:X.Y.Z-...)`);
}
if (depC) {
  const file = (depC.env ?? []).find((e) => e.name === "CAMBIUM_REDIS_PASSWORD_FILE")?.value;
  const vols = secretVolumes(dep.spec.template.spec);
  const m = file && (depC.volumeMounts ?? []).find((m) => vols[m.name] && file.startsWith(m.mountPath + "/"));
  if (!file) fail("cambiumd: CAMBIUM_REDIS_PASSWORD_FILE is not set");
  else if (!m) fail(`cambiumd: ${file} is not on a mounted Secret`);
  else if (redisSecret && vols[m.name] !== redisSecret) fail(`cambiumd reads Secret ${vols[m.name]}, Redis ${redisSecret}`);
}

// NetworkPolicy: Redis pods admit cambiumd pods on 6379, nothing else.
const labelsOf = (w) => w?.spec.template.metadata.labels ?? {};
const selects = (sel, labels) => Object.entries(sel?.matchLabels ?? {}).every(([k, v]) => labels[k] === v);
const policies = docs.filter((d) => d.kind === "NetworkPolicy");
const redisPolicies = policies.filter((p) => redis && selects(p.spec.podSelector, labelsOf(redis)));
if (!redisPolicies.length) fail("no NetworkPolicy selects the Redis pods");
for (const p of redisPolicies) {
  if (!(p.spec.policyTypes ?? []).includes("Ingress")) fail(`NetworkPolicy ${p.metadata.name}: not an Ingress policy`);
  for (const rule of p.spec.ingress ?? []) {
    const from = rule.from ?? [];
    if (!from.length) fail(`NetworkPolicy ${p.metadata.name}: a rule admits every source`);
    for (const peer of from)
      if (peer.ipBlock || peer.namespaceSelector || !peer.podSelector || !selects(peer.podSelector, labelsOf(dep)) ||
          !Object.keys(peer.podSelector.matchLabels ?? {}).length)
        fail(`NetworkPolicy ${p.metadata.name}: admits ${JSON.stringify(peer)}, not only cambiumd pods`);
    const ports = (rule.ports ?? []).map((x) => x.port);
    if (!ports.length || ports.some((x) => x !== 6379 && x !== "redis")) fail(`NetworkPolicy ${p.metadata.name}: ports ${JSON.stringify(ports)}, not only 6379`);
  }
}

// /metrics: on its own port (--metrics-listen), not in the Service, open to pods only.
if (depC) {
  const a = depC.args ?? [];
  const i = a.indexOf("--metrics-listen");
  const mport = i >= 0 ? Number(String(a[i + 1]).split(":").pop()) : NaN;
  if (!(mport > 0)) fail("cambiumd: /metrics is not on its own port (--metrics-listen)");
  else {
    const ann = dep.spec.template.metadata.annotations ?? {};
    if (ann["prometheus.io/port"] !== String(mport)) fail(`prometheus.io/port is not the metrics port ${mport}`);
    const svc = find("Service", "cambiumd");
    const portNames = Object.fromEntries((depC.ports ?? []).map((p) => [p.name, p.containerPort]));
    for (const p of svc?.spec.ports ?? []) {
      const target = typeof p.targetPort === "string" ? portNames[p.targetPort] : p.targetPort ?? p.port;
      if (target === mport || p.port === mport) fail(`Service cambiumd exposes the metrics port ${mport}`);
    }
    const depPolicies = policies.filter((p) => selects(p.spec.podSelector, labelsOf(dep)));
    if (!depPolicies.length) fail("no NetworkPolicy selects the cambiumd pods (the metrics port is open to all)");
    for (const p of depPolicies)
      for (const rule of p.spec.ingress ?? []) {
        const ports = (rule.ports ?? []).map((x) => x.port);
        const covers = !ports.length || ports.includes(mport) || ports.includes("metrics");
        if (covers && (!(rule.from ?? []).length || rule.from.some((peer) => peer.ipBlock)))
          fail(`NetworkPolicy ${p.metadata.name}: the metrics port ${mport} is open beyond the pod network`);
      }
  }
}
console.log(`${docs.length} documents, ${failures} failures`);
process.exit(failures ? 1 : 0);
