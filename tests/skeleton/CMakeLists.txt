cambium_test(test_skeleton SOURCES test_skeleton.cpp LIBS cambium_skeleton)
