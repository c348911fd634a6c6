add_library(cambium_compute STATIC runtime.cpp sparse_field.cpp)
target_link_libraries(cambium_compute PUBLIC cambium_model cambium_kernels OpenCL::OpenCL TBB::tbb)
target_compile_definitions(cambium_compute PUBLIC CL_TARGET_OPENCL_VERSION=120)

# Build step: the embedded program must compile on the default OpenCL device, so a
# kernel syntax error fails the build rather than the first request.
add_executable(cambium_clcheck clcheck.cpp)
target_link_libraries(cambium_clcheck PRIVATE cambium_compute)
add_custom_command(TARGET cambium_clcheck POST_BUILD
  COMMAND ${CMAKE_COMMAND} -E env POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache $<TARGET_FILE:cambium_clcheck>
  COMMENT "Compiling the embedded OpenCL kernels on the default device")
