// Instantiates the header's main templates (scripts/header_tu.sh).
template class presentpostures::SetupModel<double>;
template class presentpostures::SetupModel<float>;
