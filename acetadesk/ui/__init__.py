"""The desktop window (Qt): it shows the Qt-free workspace and forwards what the user does."""
