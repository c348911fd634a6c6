# deploy/: nginx front, kustomization and Kubernetes schemas, Dockerfile, systemd unit.
add_test(NAME deploy_lint COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/deploy_lint.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy_lint PROPERTIES TIMEOUT 600)
