// The embedded OpenCL program (flattened eval.cl) and the SHA-256 of its text.
#pragma once
namespace cambium::kernels {
extern const char* const eval_source;
extern const char* const eval_sha256;
}  // namespace cambium::kernels
