"""The uncertainty of every number (spec 19): a seeded block bootstrap over the walls' cells,
and the model terms the points cannot show (an imputed wall, an auto transition, the ends)."""
