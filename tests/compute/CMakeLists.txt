cambium_test(test_device_host SOURCES test_device_host.cpp LIBS cambium_compute cambium_spec cambium_skeleton)

# The same device-vs-host checks on PoCL's second CPU driver ("basic": one thread, no
# work-group vectoriser), selected through the environment like any other device.
add_test(NAME device_host_pocl_basic COMMAND test_device_host --gtest_filter=DeviceHost.*)
set_tests_properties(device_host_pocl_basic PROPERTIES ENVIRONMENT
  "POCL_DEVICES=basic;CAMBIUM_CL_DEVICE=basic;POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache")

# Golden digests of everything derived from fixed field programs (builders, host and device
# evaluators, preview), recorded bit for bit.
cambium_test(test_golden_field SOURCES test_golden_field.cpp
  LIBS cambium_compute cambium_preview_trace cambium_spec cambium_skeleton)

# Compile-time checks: a kernel launch whose arguments do not match the kernel's
# parameters (compute/launch.hpp) and a slot record whose fields overlap or leave the
# slot (kernels/field.h) must fail to compile; launch_ok is the control.
set(_cc_flags -std=c++17 -fsyntax-only -DCL_TARGET_OPENCL_VERSION=120 -I${PROJECT_SOURCE_DIR}/server
    -I${PROJECT_SOURCE_DIR} -I${PROJECT_BINARY_DIR}/server/compute/gen)
add_test(NAME KernelCompileCheck.LaunchOk
  COMMAND ${CMAKE_CXX_COMPILER} ${_cc_flags} ${CMAKE_CURRENT_SOURCE_DIR}/compile_fail/launch_ok.cpp)
foreach(_case launch_wrong_type launch_wrong_count layout_overlap layout_outside)
  add_test(NAME KernelCompileCheck.${_case}
    COMMAND ${CMAKE_CXX_COMPILER} ${_cc_flags} ${CMAKE_CURRENT_SOURCE_DIR}/compile_fail/${_case}.cpp)
  set_tests_properties(KernelCompileCheck.${_case} PROPERTIES PASS_REGULAR_EXPRESSION "static assertion failed")
endforeach()
