cambium_test(test_bark SOURCES test_bark.cpp LIBS cambium_bark cambium_spec cambium_skeleton)
