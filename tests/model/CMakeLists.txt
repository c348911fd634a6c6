cambium_test(test_model SOURCES test_model.cpp LIBS cambium_model cambium_spec)
cambium_test(test_cone_blend SOURCES test_cone_blend.cpp LIBS cambium_model cambium_spec)
cambium_test(test_blobtree SOURCES test_blobtree.cpp LIBS cambium_model cambium_spec)
cambium_test(test_figures SOURCES test_figures.cpp LIBS cambium_model cambium_spec)
