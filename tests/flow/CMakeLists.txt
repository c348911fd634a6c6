cambium_test(test_flow_kernels SOURCES test_flow_kernels.cpp LIBS cambium_flow cambium_spec cambium_skeleton)
cambium_test(test_flow SOURCES test_flow.cpp LIBS cambium_flow cambium_spec cambium_skeleton)

# The same device-vs-host checks on PoCL's second CPU driver ("basic"), as tests/compute does.
add_test(NAME flow_kernels_pocl_basic COMMAND test_flow_kernels --gtest_filter=FlowKernels.*)
set_tests_properties(flow_kernels_pocl_basic PROPERTIES ENVIRONMENT
  "POCL_DEVICES=basic;CAMBIUM_CL_DEVICE=basic;POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache")
