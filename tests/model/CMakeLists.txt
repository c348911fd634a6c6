cambium_test(test_model SOURCES test_model.cpp LIBS cambium_model cambium_spec)
