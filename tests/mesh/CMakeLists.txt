cambium_test(test_mesher SOURCES test_mesher.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
