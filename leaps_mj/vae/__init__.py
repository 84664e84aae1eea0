"""The program VAE: tensors of programs, the model, training and evaluation."""
