"""AcetaDesk: CT of an acetabular fracture to a hollow, fracture-preserving, printable shell."""

__version__ = "0.1.0"
