#include "compute/runtime.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>

#include "kernels/kernels.hpp"

// The preview ray-marcher (kernels/render.cl), embedded by kernels/CMakeLists.txt.
namespace cambium::kernels {
extern const char* const render_source;
extern const char* const render_sha256;
}  // namespace cambium::kernels

namespace cambium::compute {

namespace {

std::string lower(std::string s) {
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    return s;
}

bool is_index(const std::string& s) {
    return !s.empty() && std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c); });
}

// True when `want` selects the item (index i, name n). Empty selects everything.
bool selects(const std::string& want, size_t i, const std::string& n) {
    if (want.empty()) return true;
    if (is_index(want)) return std::stoul(want) == i;
    return lower(n).find(lower(want)) != std::string::npos;
}

std::string trim(std::string s) {
    while (!s.empty() && (s.back() == '\0' || std::isspace((unsigned char)s.back()))) s.pop_back();
    return s;
}

bool writable_dir(const std::string& d) {
    std::error_code ec;
    std::filesystem::create_directories(d, ec);
    return ::access(d.c_str(), W_OK | X_OK) == 0;
}

}  // namespace

Selector Selector::from_env() {
    Selector s;
    if (const char* p = std::getenv("CAMBIUM_CL_PLATFORM")) s.platform = p;
    if (const char* d = std::getenv("CAMBIUM_CL_DEVICE")) s.device = d;
    return s;
}

std::string configure_kernel_cache() {
    if (const char* set = std::getenv("POCL_CACHE_DIR"); set && *set) {
        writable_dir(set);
        return set;
    }
    std::vector<std::string> candidates;
    if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) candidates.push_back(std::string(x) + "/cambium/pocl");
    if (const char* h = std::getenv("HOME"); h && *h) candidates.push_back(std::string(h) + "/.cache/cambium/pocl");
    candidates.push_back("/tmp/cambium-pocl-" + std::to_string(::getuid()));
    for (const auto& c : candidates)
        if (writable_dir(c)) {
            ::setenv("POCL_CACHE_DIR", c.c_str(), 0);
            return c;
        }
    return {};
}

std::vector<DeviceInfo> list_devices() {
    configure_kernel_cache();
    std::vector<DeviceInfo> out;
    std::vector<cl::Platform> platforms;
    try {
        cl::Platform::get(&platforms);
    } catch (const cl::Error&) {
        return out;  // CL_PLATFORM_NOT_FOUND_KHR: no ICD installed
    }
    for (size_t p = 0; p < platforms.size(); ++p) {
        std::vector<cl::Device> devs;
        try {
            platforms[p].getDevices(CL_DEVICE_TYPE_ALL, &devs);
        } catch (const cl::Error&) {
            continue;  // a platform without devices
        }
        for (size_t d = 0; d < devs.size(); ++d) {
            DeviceInfo di;
            di.platform_index = int(p);
            di.device_index = int(d);
            di.platform = trim(platforms[p].getInfo<CL_PLATFORM_NAME>());
            di.device = trim(devs[d].getInfo<CL_DEVICE_NAME>());
            di.version = trim(devs[d].getInfo<CL_DEVICE_VERSION>());
            di.driver = trim(devs[d].getInfo<CL_DRIVER_VERSION>());
            di.is_cpu = (devs[d].getInfo<CL_DEVICE_TYPE>() & CL_DEVICE_TYPE_CPU) != 0;
            out.push_back(di);
        }
    }
    return out;
}

namespace {
std::string available(const std::vector<DeviceInfo>& devices) {
    std::string have;
    for (const auto& d : devices)
        have += "\n  [" + std::to_string(d.platform_index) + "." + std::to_string(d.device_index) + "] " + d.platform +
                " / " + d.device;
    return have.empty() ? std::string(" none (is pocl-opencl-icd installed?)") : have;
}
}  // namespace

std::shared_ptr<Runtime> Runtime::create(const Selector& sel) {
    configure_kernel_cache();
    const auto devices = list_devices();
    for (const auto& d : devices)
        if (selects(sel.platform, d.platform_index, d.platform) && selects(sel.device, d.device_index, d.device))
            return open(d);
    throw std::runtime_error("no OpenCL device matches platform '" + sel.platform + "' device '" + sel.device +
                             "'; available:" + available(devices));
}

std::vector<std::shared_ptr<Runtime>> Runtime::create_all(const Selector& sel) {
    configure_kernel_cache();
    const auto devices = list_devices();
    std::vector<std::string> wants;
    if (!sel.device.empty() && lower(trim(sel.device)) != "all") {
        std::string item;
        for (char c : sel.device + ",") {
            if (c != ',') {
                item += c;
                continue;
            }
            while (!item.empty() && std::isspace((unsigned char)item.front())) item.erase(item.begin());
            item = trim(item);
            if (!item.empty()) wants.push_back(item);
            item.clear();
        }
    }
    std::vector<std::shared_ptr<Runtime>> out;
    std::vector<bool> taken(devices.size(), false);
    auto take = [&](size_t i) {
        if (taken[i]) return;
        taken[i] = true;
        out.push_back(open(devices[i]));
    };
    if (wants.empty()) {
        for (size_t i = 0; i < devices.size(); ++i)
            if (selects(sel.platform, devices[i].platform_index, devices[i].platform)) take(i);
    } else {
        for (const std::string& w : wants) {
            bool any = false;
            for (size_t i = 0; i < devices.size(); ++i)
                if (selects(sel.platform, devices[i].platform_index, devices[i].platform) &&
                    selects(w, devices[i].device_index, devices[i].device)) {
                    take(i);
                    any = true;
                }
            if (!any)
                throw std::runtime_error("no OpenCL device matches platform '" + sel.platform + "' device '" + w +
                                         "'; available:" + available(devices));
        }
    }
    if (out.empty())
        throw std::runtime_error("no OpenCL device matches platform '" + sel.platform + "'; available:" +
                                 available(devices));
    return out;
}

std::shared_ptr<Runtime> Runtime::open(const DeviceInfo& di) {
    const DeviceInfo* chosen = &di;
    auto rt = std::shared_ptr<Runtime>(new Runtime());
    std::vector<cl::Platform> platforms;
    cl::Platform::get(&platforms);
    std::vector<cl::Device> devs;
    platforms[chosen->platform_index].getDevices(CL_DEVICE_TYPE_ALL, &devs);
    rt->device_ = devs[chosen->device_index];
    rt->platform_name_ = chosen->platform;
    rt->device_name_ = chosen->device;
    rt->driver_ = chosen->driver;
    rt->label_ = std::to_string(chosen->platform_index) + "." + std::to_string(chosen->device_index) + " " +
                 chosen->device;
    rt->compute_units_ = std::max<cl_uint>(1, rt->device_.getInfo<CL_DEVICE_MAX_COMPUTE_UNITS>());
    rt->context_ = cl::Context(rt->device_);
    const auto t0 = std::chrono::steady_clock::now();
    auto build = [&](const char* source, const char* what) {
        cl::Program prog(rt->context_, std::string(source));
        try {
            prog.build({rt->device_}, "-cl-std=CL1.2");
        } catch (const cl::Error& e) {
            std::string log;
            try {
                log = prog.getBuildInfo<CL_PROGRAM_BUILD_LOG>(rt->device_);
            } catch (const cl::Error&) {
                log = "(build log unavailable)";
            }
            throw std::runtime_error(std::string("OpenCL program build failed (") + what + ") on " + rt->describe() +
                                     ": " + cl_error_name(e.err()) + "\n" + log);
        }
        return prog;
    };
    rt->program_ = build(kernels::eval_source, "eval.cl");
    rt->flow_program_ = build(kernels::flow_source, "flow.cl");
    rt->render_program_ = build(kernels::render_source, "render.cl");
    rt->build_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return rt;
}

const std::string& Runtime::kernel_hash() const {
    static const std::string h = kernels::eval_sha256;
    return h;
}

const std::string& Runtime::flow_kernel_hash() const {
    static const std::string h = kernels::flow_sha256;
    return h;
}

const std::string& Runtime::render_kernel_hash() const {
    static const std::string h = kernels::render_sha256;
    return h;
}

std::string Runtime::describe() const { return platform_name_ + " / " + device_name_ + " (" + driver_ + ")"; }

std::string cl_error_name(int code) {
    switch (code) {
#define CM_CL_ERR(x) case x: return std::string(#x) + " (" + std::to_string(code) + ")";
        CM_CL_ERR(CL_DEVICE_NOT_FOUND) CM_CL_ERR(CL_DEVICE_NOT_AVAILABLE) CM_CL_ERR(CL_COMPILER_NOT_AVAILABLE)
        CM_CL_ERR(CL_MEM_OBJECT_ALLOCATION_FAILURE) CM_CL_ERR(CL_OUT_OF_RESOURCES) CM_CL_ERR(CL_OUT_OF_HOST_MEMORY)
        CM_CL_ERR(CL_BUILD_PROGRAM_FAILURE) CM_CL_ERR(CL_INVALID_VALUE) CM_CL_ERR(CL_INVALID_DEVICE)
        CM_CL_ERR(CL_INVALID_BINARY) CM_CL_ERR(CL_INVALID_BUILD_OPTIONS) CM_CL_ERR(CL_INVALID_PROGRAM)
        CM_CL_ERR(CL_INVALID_KERNEL_NAME) CM_CL_ERR(CL_INVALID_ARG_INDEX) CM_CL_ERR(CL_INVALID_ARG_VALUE)
        CM_CL_ERR(CL_INVALID_ARG_SIZE) CM_CL_ERR(CL_INVALID_KERNEL_ARGS) CM_CL_ERR(CL_INVALID_WORK_GROUP_SIZE)
        CM_CL_ERR(CL_INVALID_WORK_ITEM_SIZE) CM_CL_ERR(CL_INVALID_GLOBAL_WORK_SIZE) CM_CL_ERR(CL_INVALID_BUFFER_SIZE)
        CM_CL_ERR(CL_INVALID_MEM_OBJECT) CM_CL_ERR(CL_INVALID_COMMAND_QUEUE) CM_CL_ERR(CL_INVALID_CONTEXT)
#undef CM_CL_ERR
        default: return "OpenCL error " + std::to_string(code);
    }
}

}  // namespace cambium::compute
