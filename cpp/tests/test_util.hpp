// Shared helpers for the C++ tests: seeded random data.
#pragma once

#include <Eigen/Dense>
#include <random>

#include "gpsafe/kernels.hpp"

namespace gpsafe_test {

inline gpsafe::RowMatrixXd random_matrix(int rows, int cols, unsigned seed, double scale = 1.0) {
  std::mt19937 gen(seed);
  std::normal_distribution<double> n(0.0, scale);
  gpsafe::RowMatrixXd A(rows, cols);
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) A(i, j) = n(gen);
  return A;
}

inline Eigen::VectorXd random_vector(int n, unsigned seed, double scale = 1.0) {
  return random_matrix(n, 1, seed, scale).col(0);
}

}  // namespace gpsafe_test
