// OpenCL runtime: device selection, one context and one program built once per process.
//
// Contract: Runtime::create() picks a device (Selector), configures a writable PoCL
// kernel cache directory when the caller has not (POCL_CACHE_DIR), and builds the
// embedded programs (the field kernels, eval.cl, the particle-flow kernels, flow.cl, and
// the preview ray-marcher, render.cl);
// it throws std::runtime_error naming the platform and device, with the full build log,
// when anything fails. A Runtime is shared by threads: each evaluation
// makes its own in-order queue and kernel objects (OpenCL kernels are not thread-safe
// for clSetKernelArg).
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "compute/cl.hpp"

namespace cambium::compute {

// Platform and device: empty = first platform with a device (PoCL CPU on the embedded
// default); otherwise a decimal index or a case-insensitive substring of the name.
// Environment: CAMBIUM_CL_PLATFORM, CAMBIUM_CL_DEVICE (read by Selector::from_env).
// For Runtime::create_all, `device` may also be a comma-separated list of such selectors
// ("pthread,basic", "0,1") or "all"; empty there means every device of every platform
// that `platform` selects (empty: all platforms).
struct Selector {
    std::string platform;
    std::string device;
    static Selector from_env();
};

struct DeviceInfo {
    int platform_index, device_index;
    std::string platform, device, version, driver;
    bool is_cpu;
};
std::vector<DeviceInfo> list_devices();

// Sets POCL_CACHE_DIR (unless already set) to a writable directory:
// $XDG_CACHE_HOME/cambium/pocl, $HOME/.cache/cambium/pocl, or /tmp/cambium-pocl-<uid>.
// Returns the directory in use. Must run before the first OpenCL call to take effect.
std::string configure_kernel_cache();

class Runtime {
public:
    static std::shared_ptr<Runtime> create(const Selector& sel = Selector::from_env());
    // Every device the selector allows (see Selector), in platform/device order, each with
    // its own context and programs: the devices the service schedules work across. Throws
    // like create() when none matches or a build fails.
    static std::vector<std::shared_ptr<Runtime>> create_all(const Selector& sel);

    const cl::Context& context() const { return context_; }
    const cl::Device& device() const { return device_; }
    const cl::Program& program() const { return program_; }
    // The particle-flow kernels (kernels/flow.cl; server/flow).
    const cl::Program& flow_program() const { return flow_program_; }
    // The preview ray-marcher (kernels/render.cl; server/preview/trace.hpp).
    const cl::Program& render_program() const { return render_program_; }
    const std::string& platform_name() const { return platform_name_; }
    const std::string& device_name() const { return device_name_; }
    // SHA-256 of the embedded kernel source: part of every cache key.
    const std::string& kernel_hash() const;
    // SHA-256 of the embedded flow kernel source: part of the key of anything made by
    // server/flow (kept apart from kernel_hash so that mesh cache keys do not move with
    // flow.cl).
    const std::string& flow_kernel_hash() const;
    // SHA-256 of the embedded render kernel source (render.cl), for anything made by
    // server/preview's trace(); apart from kernel_hash for the same reason.
    const std::string& render_kernel_hash() const;
    double build_ms() const { return build_ms_; }  // all three programs
    std::string describe() const;  // "platform / device (driver)"
    // A short, stable label for metrics and logs: "<platform index>.<device index> <name>".
    const std::string& label() const { return label_; }
    unsigned compute_units() const { return compute_units_; }

private:
    cl::Context context_;
    cl::Device device_;
    cl::Program program_, flow_program_, render_program_;
    std::string platform_name_, device_name_, driver_, label_;
    unsigned compute_units_ = 1;
    double build_ms_ = 0;
    static std::shared_ptr<Runtime> open(const DeviceInfo& d);
};

// Formats an OpenCL error code as its symbolic name ("CL_OUT_OF_RESOURCES (-5)").
std::string cl_error_name(int code);

}  // namespace cambium::compute
