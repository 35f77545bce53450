//! Cable nets: net files, generator, form finding, tension-only equilibrium (issue 3).
