// Must not compile: eval_bricks launched without its last argument (compute/launch.hpp).
#include "compute/launch.hpp"
void f(cambium::compute::Launch<cambium::compute::sig::eval_bricks>& k, cl::CommandQueue& q, cl::Buffer& b) {
    k(cl::EnqueueArgs(q, cl::NDRange(1)), b, b, b, b, cl_float(0.01), cl_uint(1), cl_uint(0), cl_float(0), b);
}
