cambium_test(test_mesher SOURCES test_mesher.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
# Simplifier and LOD chains (meshoptimizer) on meshes made by the mesher.
cambium_test(test_simplify SOURCES test_simplify.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
cambium_test(test_surface SOURCES test_surface.cpp LIBS cambium_mesh cambium_spec cambium_skeleton)
