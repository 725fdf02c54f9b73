// A square sparse matrix of 2x2 blocks in compressed sparse rows (BCSR). One
// column index per four values: 9 bytes per nonzero against scalar CSR's 12.
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <vector>

#include "psys/math.hpp"

namespace psys {

struct BlockCsr {
  Index rows = 0;                // block rows (= block columns)
  std::vector<Index> row_start;  // [rows + 1] row r's blocks are [row_start[r], row_start[r + 1])
  std::vector<Index> col;        // [blocks] block column, increasing within a row
  std::vector<Mat2> val;         // [blocks]

  Index blocks() const { return static_cast<Index>(col.size()); }
  // The slot of block (r, c), or -1 if it is not in the pattern.
  Index find(Index r, Index c) const;
  Eigen::MatrixXd to_dense() const;
  Eigen::SparseMatrix<double, Eigen::RowMajor> to_eigen() const;
};

}  // namespace psys
