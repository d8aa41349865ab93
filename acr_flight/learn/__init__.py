"""Learning the policies: the CommNet / DNN networks and schemes (``networks``), trained actors and
their files (``policy``), the trainers Algorithm 1 (``algorithm1``) and MAPPO (``mappo``), the
choice of the shipped actor (``selection``), training runs with cards (``run``),
training curves (``curves``), FLOPs (``flops``) and ONNX export (``export``). Everything here needs
torch but the training settings (``args``)."""
