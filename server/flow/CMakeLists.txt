# Flow: particle chains constrained to the implicit surface (seed 000 section 3), driving
# the flow kernels (kernels/flow.cl) of the compute runtime.
add_library(cambium_flow STATIC flow.cpp flow.hpp flow_host.hpp flow_uv.cpp flow_uv.hpp)
target_link_libraries(cambium_flow PUBLIC cambium_compute cambium_model TBB::tbb)
