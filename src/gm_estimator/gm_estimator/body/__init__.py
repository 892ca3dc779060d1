"""Body model: topology, skeleton FK, BVH import, egocentrization, contacts."""
