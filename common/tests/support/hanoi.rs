//! Builds a Towers of Hanoi job file with `n` rings from one template (shared by the
//! planner tests and the planner benchmark).

/// The job file text for `n` rings on three stands, all starting on `brown`.
pub fn hanoi_job(n: usize) -> String {
    hanoi_job_on(n, 3)
}

/// The job file text for `n` rings on `stands` stands (3 to 6), all starting on `brown`.
pub fn hanoi_job_on(n: usize, stands: usize) -> String {
    let mut text = String::from("[task]\nname = \"hanoi\"\n\n");
    for name in ["blue", "red", "brown", "green", "white", "black"]
        .iter()
        .take(stands)
    {
        text.push_str(&format!(
            "[[positions]]\nname = \"{name}\"\nkind = \"stack\"\norder_by = \"radius\"\n\n"
        ));
    }
    for i in 0..n {
        text.push_str(&format!(
            "[[entities]]\nname = \"ring{i}\"\nattrs = {{ radius = {} }}\n\n",
            30 + 5 * i
        ));
    }
    let bottom_to_top: Vec<String> = (0..n).rev().map(|i| format!("\"ring{i}\"")).collect();
    text.push_str(&format!(
        "[initial]\nbrown = [{}]\n\n[[operations]]\nname = \"move_{{entity}}_to_{{to}}\"\n\
         requires = \"is_empty(to) || radius(top(to)) > radius(entity)\"\n\
         goal = \"move the {{entity}} to the {{to}}\"\n",
        bottom_to_top.join(", ")
    ));
    text
}
