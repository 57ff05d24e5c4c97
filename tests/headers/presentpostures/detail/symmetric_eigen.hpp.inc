// Instantiates the header's main templates (scripts/header_tu.sh).
template presentpostures::detail::SymmetricEigen<double, 4> presentpostures::detail::symmetric_eigen<double, 4>(
    const Eigen::Matrix<double, 4, 4>&);
template presentpostures::detail::SymmetricEigen<float, 3> presentpostures::detail::symmetric_eigen<float, 3>(
    const Eigen::Matrix<float, 3, 3>&);
