# SPDX-License-Identifier: BSD-3-Clause
# ballchain::model: the real-time layer. Dipole field, chain kinematics,
# field model with analytic Jacobians, the shape estimator and the filter.
# Header-heavy: everything is in the headers, and the one source file holds
# the explicit instantiations for 12 channels (four sensors) and the dynamic
# size that the headers declare `extern template`, so a user's translation
# unit does not compile them again. Needs Eigen and the headers of Ceres'
# TinySolver only (no libceres, no yaml-cpp).
ballchain_library(model SOURCES estimator_instances.cpp PUBLIC Eigen3::Eigen)
target_include_directories(ballchain_model SYSTEM PUBLIC $<TARGET_PROPERTY:Ceres::ceres,INTERFACE_INCLUDE_DIRECTORIES>)
target_include_directories(ballchain_model PUBLIC $<BUILD_INTERFACE:${BALLCHAIN_GENERATED_INCLUDE_DIR}>)
