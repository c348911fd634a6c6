# Every kernel's parameters as host types, for the typed launches of launch.hpp.
set(_sig_dir ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(_sig ${_sig_dir}/compute/kernel_signatures.hpp)
set(_kernel_sources ${PROJECT_SOURCE_DIR}/kernels/eval.cl ${PROJECT_SOURCE_DIR}/kernels/flow.cl
    ${PROJECT_SOURCE_DIR}/kernels/render.cl)
add_custom_command(
  OUTPUT ${_sig}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${_sig_dir}/compute
  COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/kernel_signatures.py ${_sig} ${_kernel_sources}
  DEPENDS ${_kernel_sources} ${PROJECT_SOURCE_DIR}/cmake/kernel_signatures.py
  COMMENT "Kernel signatures for typed launches")
add_library(cambium_compute STATIC runtime.cpp sparse_field.cpp pcm_excess.cpp launch.hpp ${_sig})
target_include_directories(cambium_compute PUBLIC ${_sig_dir})
target_link_libraries(cambium_compute PUBLIC cambium_model cambium_kernels OpenCL::OpenCL TBB::tbb)
target_compile_definitions(cambium_compute PUBLIC CL_TARGET_OPENCL_VERSION=120)

# Build step: the embedded program must compile on the default OpenCL device, so a
# kernel syntax error fails the build rather than the first request.
add_executable(cambium_clcheck clcheck.cpp)
target_link_libraries(cambium_clcheck PRIVATE cambium_compute)
add_custom_command(TARGET cambium_clcheck POST_BUILD
  COMMAND ${CMAKE_COMMAND} -E env POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache $<TARGET_FILE:cambium_clcheck>
  COMMENT "Compiling the embedded OpenCL kernels on the default device")
