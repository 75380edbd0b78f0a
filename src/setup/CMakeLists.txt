# ballchain::setup: the files. The setup YAML (reading, validation, writing)
# and its conversion to the model's RigModel, the labelled field CSV, the
# MLX90393 datasheet tables, atomic file replacement. yaml-cpp is private.
ballchain_library(setup SOURCES setup.cpp channel_noise.cpp field_csv.cpp atomic_file.cpp
                  PUBLIC ballchain::model PRIVATE yaml-cpp)
