# The models' tests need /usr/bin/python3 with torch (write_models.py makes their TorchScript folders).
erlvlm_add_test_suite(test_similarity SOURCES similarity_test.cc train_similarity_test.cc models_fixture.cc
                      LIBS erlvlm_similarity erlvlm_train)
target_include_directories(test_similarity PRIVATE ${CMAKE_SOURCE_DIR}/src/train)  # the loop's parts
