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
