// Builds the embedded OpenCL programs (field, flow and render kernels) on the selected device and
// prints the build time; exits non-zero with the build log on failure. Run as a build step and by hand:
//   cambium_clcheck [--list]
#include <cstdio>
#include <cstring>
#include <exception>

#include "compute/runtime.hpp"

int main(int argc, char** argv) {
    try {
        if (argc > 1 && !std::strcmp(argv[1], "--list")) {
            for (const auto& d : cambium::compute::list_devices())
                std::printf("[%d.%d] %s / %s (%s, %s)\n", d.platform_index, d.device_index, d.platform.c_str(),
                            d.device.c_str(), d.version.c_str(), d.driver.c_str());
            return 0;
        }
        auto rt = cambium::compute::Runtime::create();
        // Runtime::create builds the three embedded programs (eval.cl, flow.cl, render.cl)
        // and throws with the build log if one fails; check their entry points exist too.
        for (const char* k : {"flow_eval", "flow_forces", "flow_integrate", "flow_project", "flow_step", "flow_step_packed"})
            cl::Kernel(rt->flow_program(), k);
        cl::Kernel(rt->render_program(), "render_trace");
        std::printf("kernels %.12s, flow kernels %.12s and render kernels %.12s built on %s in %.1f ms\n",
                    rt->kernel_hash().c_str(), rt->flow_kernel_hash().c_str(), rt->render_kernel_hash().c_str(),
                    rt->describe().c_str(), rt->build_ms());
        return 0;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambium_clcheck: %s\n", e.what());
        return 1;
    }
}
