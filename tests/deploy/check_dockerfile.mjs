// Checks deploy/docker/Dockerfile: it parses and validates (dockerfile-utils, the linter
// behind the Dockerfile language server: unknown instructions, bad flags, malformed
// arguments), and it has the shape issue 22 asks of it:
//  - at least two stages, every FROM pinned (a Debian point-release tag such as 12.12, or
//    a digest; never a bare major version or "latest");
//  - the build stage installs with deploy/install-deps.sh (the same packages as CI);
//  - the last stage (the runtime) installs no -dev package and no build tool, does not run
//    install-deps.sh, copies the binaries from an earlier stage, and ends as a USER that
//    is not root.
// usage: node check_dockerfile.mjs Dockerfile   (exit 0 ok, 1 a check failed, 2 tools missing)
import { readFileSync } from "node:fs";

let DockerfileParser, validate;
try {
  ({ DockerfileParser } = await import("dockerfile-ast"));
  ({ validate } = await import("dockerfile-utils"));
} catch (e) {
  console.error("dockerfile-utils not installed: " + e.message);
  process.exit(2);
}
const text = readFileSync(process.argv[2], "utf8");
let failures = 0;
const fail = (msg) => {
  console.log("FAIL Dockerfile: " + msg);
  failures++;
};

for (const d of validate(text)) {
  // severity 1 error, 2 warning (both fail), 3 information, 4 hint
  if (d.severity <= 2) fail(`line ${d.range.start.line + 1}: ${d.message}`);
}

const df = DockerfileParser.parse(text);
const instructions = df.getInstructions();
const froms = df.getFROMs();
if (froms.length < 2) fail(`${froms.length} stage(s): a build stage and a runtime stage are wanted`);
const stageNames = new Set(froms.map((f) => f.getBuildStage()).filter(Boolean));
for (const f of froms) {
  const image = f.getImage() ?? "";
  if (stageNames.has(image)) continue;  // FROM an earlier stage
  const digest = image.includes("@sha256:");
  const tag = f.getImageTag();
  if (!digest && (!tag || tag === "latest" || !/^\d+\.\d+/.test(tag)))
    fail(`FROM ${image} is not pinned (a point-release tag such as debian:12.12, or a digest)`);
}

// Instructions of each stage, in order.
const stages = [];
for (const i of instructions) {
  if (i.getKeyword() === "FROM") stages.push([]);
  if (stages.length) stages[stages.length - 1].push(i);
}
const args = (i) => i.getArgumentsContent() ?? "";
const runs = (stage) => stage.filter((i) => i.getKeyword() === "RUN").map(args);
if (stages.length >= 2) {
  const build = stages.slice(0, -1), runtime = stages[stages.length - 1];
  if (!build.some((s) => runs(s).some((r) => r.includes("deploy/install-deps.sh"))))
    fail("no build stage runs deploy/install-deps.sh");
  const runtimeRuns = runs(runtime).join(" ");
  if (runtimeRuns.includes("install-deps.sh")) fail("the runtime stage runs install-deps.sh (every build package)");
  const buildTools = new Set(["build-essential", "cmake", "gcc", "g++", "clang", "make", "git", "npm", "nodejs", "pkg-config"]);
  for (const m of runtimeRuns.matchAll(/apt-get\s+install\s+([^&;|]*)/g)) {
    for (const word of m[1].split(/\s+/).filter((w) => w && !w.startsWith("-"))) {
      if (word.endsWith("-dev")) fail(`the runtime stage installs ${word} (a -dev package)`);
      if (buildTools.has(word)) fail(`the runtime stage installs ${word} (a build tool)`);
    }
  }
  const copies = runtime.filter((i) => i.getKeyword() === "COPY");
  if (!copies.some((c) => c.getFromFlag && c.getFromFlag()))
    fail("the runtime stage copies nothing from an earlier stage (COPY --from=...)");
  const users = runtime.filter((i) => i.getKeyword() === "USER");
  const user = users.length ? args(users[users.length - 1]).split(":")[0].trim() : "";
  if (!user) fail("the runtime stage sets no USER (it would run as root)");
  else if (user === "root" || user === "0") fail(`the runtime stage runs as ${user}`);
}
console.log(`Dockerfile: ${froms.length} stages, ${failures} failures`);
process.exit(failures ? 1 : 0);
