//! The listing `lidarflow check` prints: the graph as resolved, defaults filled in.

use std::fmt;
use std::time::Duration;

use crate::Graph;

/// Milliseconds, as short as exact: `2 ms`, `0.25 ms`.
fn ms(duration: Duration) -> String {
    format!("{} ms", duration.as_nanos() as f64 / 1e6)
}

fn budget(duration: Option<Duration>) -> String {
    duration.map_or_else(|| "-".to_string(), ms)
}

/// For example:
///
/// ```text
/// graph demo (graphs/demo.toml)
/// end-to-end budget: 40 ms
/// hang timeout: 10000 ms
///
/// id  name   kind         input  budget  restart     buffer  max_points
///  0  lidar  synthetic    -      2 ms    on-failure  -       28800
///     rate_hz = 10, rings = 16, columns = 1800, frames = unlimited, range_noise_m = 0.01, seed = 0
///  1  relay  passthrough  lidar  5 ms    on-failure  4       28800
///     work_ms = 0, sleep_ms = 0
/// ```
impl fmt::Display for Graph {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "graph {} ({})", self.name, self.file.display())?;
        writeln!(f, "end-to-end budget: {}", budget(self.end_to_end_budget))?;
        writeln!(f, "hang timeout: {}", budget(Some(self.hang_timeout)))?;
        writeln!(f)?;

        let header = [
            "id",
            "name",
            "kind",
            "input",
            "budget",
            "restart",
            "buffer",
            "max_points",
        ];
        let rows: Vec<[String; 8]> = self
            .nodes
            .iter()
            .map(|node| {
                let names: Vec<&str> = node
                    .inputs
                    .iter()
                    .filter_map(|&id| self.nodes.get(usize::from(id)))
                    .map(|input| input.name.as_str())
                    .collect();
                let input = if names.is_empty() {
                    "-".to_string()
                } else {
                    names.join(",")
                };
                let buffer = if !node.is_source() {
                    node.buffer.to_string()
                } else {
                    "-".to_string()
                };
                [
                    node.id.to_string(),
                    node.name.clone(),
                    node.kind.name().to_string(),
                    input,
                    budget(node.budget),
                    node.restart.to_string(),
                    buffer,
                    node.max_points.to_string(),
                ]
            })
            .collect();
        let mut widths = header.map(str::len);
        for row in &rows {
            for (width, cell) in widths.iter_mut().zip(row) {
                *width = (*width).max(cell.chars().count());
            }
        }
        let indent = widths[0] + 2;

        let line = |f: &mut fmt::Formatter<'_>, cells: &[&str]| -> fmt::Result {
            let mut text = String::new();
            for (column, (cell, width)) in cells.iter().zip(widths).enumerate() {
                if column == 0 {
                    text.push_str(&format!("{cell:>width$}"));
                } else {
                    text.push_str(&format!("  {cell:<width$}"));
                }
            }
            writeln!(f, "{}", text.trim_end())
        };
        line(f, &header)?;
        for (node, row) in self.nodes.iter().zip(&rows) {
            let cells: Vec<&str> = row.iter().map(String::as_str).collect();
            line(f, &cells)?;
            let mut parameters: Vec<String> = node
                .kind
                .params()
                .describe()
                .into_iter()
                .map(|(key, value)| format!("{key} = {value}"))
                .collect();
            if let Some(b) = node.end_to_end_budget {
                parameters.push(format!("end_to_end_budget = {}", budget(Some(b))));
            }
            if node.hang_timeout != self.hang_timeout {
                parameters.push(format!(
                    "hang_timeout = {}",
                    budget(Some(node.hang_timeout))
                ));
            }
            writeln!(f, "{:indent$}{}", "", parameters.join(", "))?;
        }
        Ok(())
    }
}
