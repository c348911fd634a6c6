// Must not compile: a double where eval_bricks takes a float (compute/launch.hpp).
#include "compute/launch.hpp"
void f(cambium::compute::Launch<cambium::compute::sig::eval_bricks>& k, cl::CommandQueue& q, cl::Buffer& b) {
    const double h = 0.01;
    k(cl::EnqueueArgs(q, cl::NDRange(1)), b, b, b, b, h, cl_uint(1), cl_uint(0), cl_float(0), b, cl_uint(1));
}
