cambium_test(test_spec SOURCES test_spec.cpp LIBS cambium_spec)
