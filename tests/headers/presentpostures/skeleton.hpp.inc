// Instantiates the header's main templates (scripts/header_tu.sh).
template class presentpostures::Skeleton<double>;
template class presentpostures::Skeleton<float>;
