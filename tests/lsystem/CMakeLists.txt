cambium_test(test_lsystem SOURCES test_lsystem.cpp LIBS cambium_lsystem)
