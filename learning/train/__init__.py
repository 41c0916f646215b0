"""Training loops (FDN, IDM, UPN), their losses, budgets, scale-out and training views."""
