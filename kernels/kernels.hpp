// The embedded OpenCL programs (flattened eval.cl and flow.cl) and the SHA-256 of their text.
#pragma once
namespace cambium::kernels {
extern const char* const eval_source;
extern const char* const eval_sha256;
// The particle-flow kernels (kernels/flow.cl, server/flow).
extern const char* const flow_source;
extern const char* const flow_sha256;
}  // namespace cambium::kernels
