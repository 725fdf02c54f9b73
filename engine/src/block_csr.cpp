#include "psys/block_csr.hpp"

#include <algorithm>

namespace psys {

Index BlockCsr::find(Index r, Index c) const {
  const auto b = col.begin() + row_start[r], e = col.begin() + row_start[r + 1];
  const auto it = std::lower_bound(b, e, c);
  return it != e && *it == c ? static_cast<Index>(it - col.begin()) : -1;
}

Eigen::MatrixXd BlockCsr::to_dense() const {
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(2 * rows, 2 * rows);
  for (Index r = 0; r < rows; ++r)
    for (Index k = row_start[r]; k < row_start[r + 1]; ++k) A.block<2, 2>(2 * r, 2 * col[k]) += val[k];
  return A;
}

Eigen::SparseMatrix<double, Eigen::RowMajor> BlockCsr::to_eigen() const {
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(4 * col.size());
  for (Index r = 0; r < rows; ++r)
    for (Index k = row_start[r]; k < row_start[r + 1]; ++k)
      for (int a = 0; a < 2; ++a)
        for (int b = 0; b < 2; ++b) t.emplace_back(2 * r + a, 2 * col[k] + b, val[k](a, b));
  Eigen::SparseMatrix<double, Eigen::RowMajor> A(2 * rows, 2 * rows);
  A.setFromTriplets(t.begin(), t.end());
  return A;
}

}  // namespace psys
