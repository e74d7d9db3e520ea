# Sourced by the scripts that build the trainer: makes the tests venv's PyTorch
# (torch 2.13.0, what tch 0.26 links) the one torch-sys finds
# (LIBTORCH_USE_PYTORCH runs that venv's python). Creates the venv on first use.
#   . scripts/torch-env.sh
leap_torch_python="$(scripts/python-env.sh)"
export VIRTUAL_ENV="$(dirname "$(dirname "$leap_torch_python")")"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export LIBTORCH_USE_PYTORCH=1
unset leap_torch_python
