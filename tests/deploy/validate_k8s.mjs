// Validates rendered Kubernetes manifests (a multi-document YAML file) against the
// Kubernetes API schemas of kubernetes-models (types, required fields, enums), then checks
// what issue 11 asks of them: probes on /readyz and /healthz, POCL_MAX_PTHREAD_COUNT from
// the CPU limit, a per-pod PoCL cache, the Service, HPA, PDB, Redis and an Indexed Job.
// usage: node validate_k8s.mjs RENDERED.yaml   (exit 0 valid, 1 invalid, 2 tools missing)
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
console.log(`${docs.length} documents, ${failures} failures`);
process.exit(failures ? 1 : 0);
